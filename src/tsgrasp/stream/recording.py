"""Recorded depth videos: a directory of 16-bit PNGs + ``cameras.json``, or a single ``.npz``.

Directory form (readable by any image tool; depth in millimetres, 0 = no return)::

    clip/
      cameras.json   {"format": "tsgrasp-recording", "version": 1, "depth_unit": 0.001,
                      "intrinsics": {"width", "height", "fx", "fy", "cx", "cy"[, "skew"]},
                      "frames": [{"depth": "depth/000000.png", "stamp": 0.0, "T_world_cam": [[4x4]]}, ...]}
      depth/000000.png ...

A clip's depth files may instead be float metres (0, NaN or inf = no return), as ROS ``32FC1`` images and
simulators give them: single-channel 32-bit float TIFFs or ``.npy`` ``(H, W)`` arrays (integer ``.npy`` are
counts like the PNGs). Such a clip is read into 0.1 mm counts (millimetres where the depth reaches past 6.5 m),
so its ``depth_unit`` does not apply; every frame of a clip is of one kind.

``.npz`` form: ``depth (T, H, W) uint16``, ``K (3, 3)``, ``T_world_cams (T, 4, 4)``, ``stamps (T,)``,
``depth_unit ()``; a float ``depth`` is metres, read as above. Both are written atomically (temp name, then
rename).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image

from ..atomic import atomic_path
from ..files import read_json as read_json_file
from ..files import resolve_inside
from ..geometry import depth_from_uint16, depth_to_uint16
from .checks import check_intrinsics, check_positive, depth_in_metres

if TYPE_CHECKING:
    from .clouds import PointClip
    from .rosbag import BagConfig
    from .tum import TumConfig

log = logging.getLogger(__name__)

DEPTH_SUFFIXES = {".png", ".tif", ".tiff", ".npy"}
FINE_UNIT = 1e-4  # metres per count for float depth: 0.1 mm, far below a 5 mm voxel, up to 6.55 m
FAR_UNIT = 1e-3  # beyond that, millimetres (up to 65.5 m)

FORMAT = "tsgrasp-recording"


@dataclass
class Recording:
    """A depth video: ``T`` frames of ``(H, W)`` integer depth, one intrinsic matrix, poses and stamps."""

    depth: np.ndarray  # (T, H, W) uint16 counts of depth_unit
    K: np.ndarray  # (3, 3)
    T_world_cams: np.ndarray  # (T, 4, 4)
    stamps: np.ndarray  # (T,) seconds
    depth_unit: float = 0.001
    from_float: bool = False  # read from float metres (counts of a unit the reader chose, no sensor's unit)

    def __post_init__(self) -> None:
        n = len(self.depth)
        if self.depth.ndim != 3 or self.T_world_cams.shape != (n, 4, 4) or self.stamps.shape != (n,):
            raise ValueError(f"Recording: expected depth (T, H, W), T_world_cams (T, 4, 4), stamps (T,); got "
                             f"{self.depth.shape}, {self.T_world_cams.shape}, {self.stamps.shape}")
        if not np.issubdtype(self.depth.dtype, np.integer):
            raise ValueError(f"Recording: expected integer depth counts of depth_unit, got dtype {self.depth.dtype}")
        check_positive(self.depth_unit, "Recording: depth_unit", "metres per count")
        check_intrinsics(self.K, self.depth.shape[2], self.depth.shape[1])

    def __len__(self) -> int:
        return len(self.depth)

    def frames(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
        """``(depth, K, T_world_cam, stamp)`` per frame, ready for ``GraspDetector.push``: depth as float32
        metres converted with the recording's own ``depth_unit``, so no detector setting can misread it."""
        for i in range(len(self)):
            yield depth_from_uint16(self.depth[i], self.depth_unit), self.K, self.T_world_cams[i], float(self.stamps[i])

    @classmethod
    def from_metres(cls, depth_m: np.ndarray, K: np.ndarray, T_world_cams: np.ndarray,
                    stamps: np.ndarray | None = None, depth_unit: float = 0.001) -> Recording:
        stamps = np.arange(len(depth_m), dtype=float) / 10 if stamps is None else np.asarray(stamps, float)
        return cls(depth_to_uint16(depth_m, depth_unit), np.asarray(K, float), np.asarray(T_world_cams, float),
                   stamps, depth_unit)


def is_clip_directory(path: Path) -> bool:
    """``path`` holds a clip and nothing else (``cameras.json`` and ``depth/`` of PNGs or ``points/`` of clouds),
    so replacing it loses nothing that a clip writer did not write."""
    entries = {p.name for p in path.iterdir()}
    if not entries <= {"cameras.json", "depth", "points"} or "cameras.json" not in entries:
        return False
    suffixes = {"depth": DEPTH_SUFFIXES, "points": {".ply", ".pcd", ".npy"}}
    return all(holds_only(path / d, ok) for d, ok in suffixes.items())


def holds_only(folder: Path, suffixes: set[str]) -> bool:
    """``folder`` is absent, or a directory of plain files with these suffixes."""
    return not folder.exists() or (folder.is_dir() and all(f.suffix in suffixes and f.is_file()
                                                           for f in folder.iterdir()))


def check_clip_target(path: Path) -> None:
    """Refuse a clip-directory target that exists and is not a previous clip: replacing it would delete the
    user's files."""
    if path.is_file() or path.is_symlink():
        raise ValueError(f"{path}: exists and is a file; expected a new directory for the clip "
                         "(or a name ending in .npz for a single file)")
    if path.is_dir() and any(path.iterdir()) and not is_clip_directory(path):
        raise ValueError(f"{path}: exists and holds files that are not a clip (expected nothing, or only "
                         "cameras.json and depth/*.png or points/*.ply from an earlier export); choose a new "
                         "directory, or remove it first: it would be replaced")


def write_recording(rec: Recording, path: Path) -> Path:
    """Write ``rec`` to ``path``: a ``.npz`` file if the name ends so, else a PNG directory. An existing
    directory is replaced only if it is empty or an earlier clip (:func:`check_clip_target`)."""
    path = Path(path)
    if path.suffix == ".npz":
        with atomic_path(path) as tmp:
            np.savez_compressed(tmp, depth=rec.depth, K=rec.K, T_world_cams=rec.T_world_cams, stamps=rec.stamps,
                                depth_unit=np.float64(rec.depth_unit))
        return path
    check_clip_target(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "depth").mkdir(parents=True)
    frames = []
    for i, d in enumerate(rec.depth):
        name = f"depth/{i:06d}.png"
        Image.fromarray(d.astype(np.uint16)).save(tmp / name)
        frames.append({"depth": name, "stamp": float(rec.stamps[i]), "T_world_cam": rec.T_world_cams[i].tolist()})
    h, w = rec.depth.shape[1:]
    K = rec.K
    intrinsics = {"width": w, "height": h, "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
    if K[0, 1] != 0:  # optional key, so clips without skew stay readable by tools that know only the four
        intrinsics["skew"] = K[0, 1]
    meta = {"format": FORMAT, "version": 1, "depth_unit": rec.depth_unit, "intrinsics": intrinsics,
            "frames": frames}
    (tmp / "cameras.json").write_text(json.dumps(meta, indent=1))
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
    return path


def read_recording(path: Path, bag: BagConfig | None = None, tum: TumConfig | None = None
                   ) -> Recording | PointClip:
    """Read any form (a depth clip directory or ``.npz``, a point-cloud clip directory, ``tsgrasp.stream.clouds``,
    a ROS bag, ``tsgrasp.stream.rosbag``, whose topics and frames ``bag`` picks, a TUM RGB-D layout,
    ``tsgrasp.stream.tum``, read as ``tum`` says, or a lone point cloud, ``tsgrasp.stream.single``, which also
    reads a lone depth image given its intrinsics); every error names the file and what was expected there.

    Depth file names in ``cameras.json`` must stay inside the clip directory (``tsgrasp.files``).
    """
    from .rosbag import is_bag, read_bag
    from .single import is_single_file, read_single
    from .tum import is_tum, read_tum

    path = Path(path)
    if not path.exists():
        raise ValueError(f"recording {path} does not exist (expected a directory with cameras.json, a .npz, a ROS "
                         "bag, a TUM RGB-D sequence, or one PLY / PCD / .npy cloud or depth image)")
    for options, flag, kind, what in (
            (bag, "--bag.*", is_bag, "ROS bags (a ROS 1 .bag, a ROS 2 bag directory with metadata.yaml)"),
            (tum, "--tum.*", is_tum, "TUM RGB-D sequences (a directory with depth.txt)")):
        if options is not None and not options.is_default() and not kind(path):
            raise ValueError(f"{flag} options apply to {what}; {path} is not one")
    if is_bag(path):
        rec = read_bag(path, bag) if bag is not None else read_bag(path)
    elif is_tum(path):
        rec = read_tum(path, tum) if tum is not None else read_tum(path)
    elif is_single_file(path):
        rec = read_single(path)
    elif path.is_file():
        rec = read_npz(path)
    else:
        from .clouds import is_point_clip_meta, read_point_clip

        meta = read_json(path / "cameras.json")  # once: either reader checks the kind it expects
        rec = read_point_clip(path, meta) if is_point_clip_meta(meta) else read_directory(path, meta)
    if len(rec) == 0:
        raise ValueError(f"{path}: the recording holds no frames; expected at least one")
    return rec


def read_npz(path: Path) -> Recording:
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: expected a recording (.npz archive with depth, K, T_world_cams, stamps, "
                         "depth_unit) or a directory with cameras.json; this file is not a zip archive")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = {"depth", "K", "T_world_cams", "stamps"} - set(z.files)
            if missing and "poses_cam" in z.files:
                raise ValueError(f"{path}: holds grasps written by `tsgrasp stream --out` (poses_cam, widths, ...), "
                                 "not a recording; expected arrays depth, K, T_world_cams, stamps")
            if missing:
                raise ValueError(f"{path}: expected arrays depth, K, T_world_cams, stamps; missing {sorted(missing)}")
            arrays = {k: z[k] for k in ("depth", "K", "T_world_cams", "stamps")}
            unit = float(z["depth_unit"]) if "depth_unit" in z.files else None
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        raise ValueError(f"{path}: the .npz archive is corrupt or truncated ({err})") from err
    if np.issubdtype(arrays["depth"].dtype, np.floating):
        return build_from_metres(path, arrays["depth"], arrays["K"], arrays["T_world_cams"], arrays["stamps"])
    return build(path, arrays["depth"], arrays["K"], arrays["T_world_cams"], arrays["stamps"],
                 default_unit(path, unit))


def default_unit(source: Path, unit: float | None) -> float:
    if unit is None:
        log.warning("%s declares no depth_unit; assuming millimetres (0.001 m per count) as the format says",
                    source)
        return 0.001
    return unit


def build(source: Path, depth, K, T_world_cams, stamps, depth_unit) -> Recording:
    """A ``Recording`` whose validation errors name ``source``."""
    try:
        return Recording(np.asarray(depth), np.asarray(K, dtype=float), np.asarray(T_world_cams, dtype=float),
                         np.asarray(stamps, dtype=float), float(depth_unit))
    except (ValueError, TypeError) as err:
        raise ValueError(f"{source}: {err}") from err


def build_from_metres(source: Path, depth_m, K, T_world_cams, stamps) -> Recording:
    """A ``Recording`` of float-metre depth ``(T, H, W)`` as counts of :data:`FINE_UNIT` (:data:`FAR_UNIT` when
    the depth reaches past what 16 bits of the fine unit hold); depth that looks like millimetres is refused."""
    depth_m = np.asarray(depth_m)
    for i, frame in enumerate(depth_m):
        try:
            depth_in_metres(frame, FINE_UNIT, (0.0, np.inf))
        except ValueError as err:
            raise ValueError(f"{source}: frame {i}: {err}") from err
    valid = depth_m[np.isfinite(depth_m) & (depth_m > 0)]
    unit = FINE_UNIT if len(valid) == 0 or valid.max() <= np.iinfo(np.uint16).max * FINE_UNIT else FAR_UNIT
    beyond = np.count_nonzero(valid > np.iinfo(np.uint16).max * unit)
    if beyond:
        log.warning("%s: %d depth pixels lie beyond %.1f m and are read as no return", source, beyond,
                    np.iinfo(np.uint16).max * unit)
    rec = build(source, depth_to_uint16(depth_m, unit), K, T_world_cams, stamps, unit)
    return dataclasses.replace(rec, from_float=True)


def read_directory(path: Path, meta: dict) -> Recording:
    """A depth clip directory, ``meta`` its parsed ``cameras.json`` (:func:`read_json`)."""
    meta_path = path / "cameras.json"
    check_depth_meta(meta_path, meta)
    intr = meta["intrinsics"]
    K = np.array([[intr["fx"], intr.get("skew", 0.0), intr["cx"]], [0, intr["fy"], intr["cy"]], [0, 0, 1.0]])
    files = [resolve_inside(path, f["depth"], meta_path) for f in meta["frames"]]
    depth = [read_depth_file(file, intr) for file in files]
    poses = [f["T_world_cam"] for f in meta["frames"]] or np.zeros((0, 4, 4))
    stamps = [f["stamp"] for f in meta["frames"]]
    floats = [np.issubdtype(d.dtype, np.floating) for d in depth]
    if any(floats) and not all(floats):
        kinds = {True: "float metres", False: "integer counts"}
        raise ValueError(f"{meta_path}: every frame's depth must be of one kind; {files[0].name} holds "
                         f"{kinds[floats[0]]} but {files[floats.index(not floats[0])].name} holds "
                         f"{kinds[not floats[0]]}")
    if any(floats):
        return build_from_metres(meta_path, np.stack(depth), K, poses, stamps)
    shape = (0, int(intr["height"]), int(intr["width"]))
    return build(meta_path, np.stack(depth) if depth else np.zeros(shape, np.uint16), K, poses, stamps,
                 default_unit(meta_path, meta.get("depth_unit")))


def read_json(meta_path: Path) -> dict:
    """``cameras.json`` parsed, with a ``frames`` list (either clip kind)."""
    if not meta_path.exists():
        raise ValueError(f"{meta_path.parent}: expected a cameras.json beside the depth PNGs or point clouds")
    meta = read_json_file(meta_path, "a clip description with a frames list")
    if not isinstance(meta, dict) or not isinstance(meta.get("frames"), list):
        raise ValueError(f'{meta_path}: expected {{"frames": [...], ...}} (tsgrasp.stream.recording, '
                         "tsgrasp.stream.clouds); frames are missing")
    return meta


def check_depth_meta(meta_path: Path, meta: dict) -> None:
    """The structure of a depth clip's ``cameras.json``, checked so later errors cannot be a bare ``KeyError``."""
    expected = ('expected {"depth_unit": metres per count, "intrinsics": {"width", "height", "fx", "fy", "cx", '
                '"cy"}, "frames": [{"depth": file, "stamp": seconds, "T_world_cam": 4x4}, ...]}')
    if not isinstance(meta, dict) or not isinstance(meta.get("intrinsics"), dict) or not isinstance(
            meta.get("frames"), list):
        raise ValueError(f"{meta_path}: {expected}; intrinsics or frames are missing")
    missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in meta["intrinsics"]]
    if missing:
        raise ValueError(f"{meta_path}: intrinsics lack {missing}; {expected}")
    check_frames(meta_path, meta["frames"], "depth", expected)


def check_frames(meta_path: Path, frames: list, file_key: str, expected: str) -> None:
    """Every frame of ``cameras.json`` names its ``file_key`` file, a stamp and a 4x4 pose."""
    for i, f in enumerate(frames):
        if not isinstance(f, dict) or not {file_key, "stamp", "T_world_cam"} <= set(f):
            raise ValueError(f"{meta_path}: frame {i} is {f!r}; {expected}")
        if np.shape(f["T_world_cam"]) != (4, 4):
            raise ValueError(f"{meta_path}: frame {i}'s T_world_cam has shape {np.shape(f['T_world_cam'])}, "
                             "expected (4, 4)")


def read_depth_file(file: Path, intr: dict | None) -> np.ndarray:
    """One frame's depth, ``(H, W)``: integer counts (16-bit PNG or TIFF, integer ``.npy``) or float metres
    (32-bit float TIFF, float ``.npy``); its size checked against ``intr`` (width, height) where given."""
    if file.suffix.lower() not in DEPTH_SUFFIXES:
        raise ValueError(f"{file}: expected a depth image ending in {sorted(DEPTH_SUFFIXES)} (16-bit PNG counts, "
                         f"float TIFF or .npy metres), got {file.suffix or 'no suffix'}")
    img = read_npy_depth(file) if file.suffix.lower() == ".npy" else read_image_depth(file)
    if intr is not None and img.shape != (intr["height"], intr["width"]):
        raise ValueError(f"{file}: expected {intr['width']}x{intr['height']} like the intrinsics, "
                         f"got {img.shape[1] if img.ndim > 1 else '?'}x{img.shape[0] if img.ndim else '?'}")
    if np.issubdtype(img.dtype, np.floating):
        return img.astype(np.float32)
    if not np.issubdtype(img.dtype, np.integer) or img.dtype.itemsize < 2:
        raise ValueError(f"{file}: expected 16-bit depth counts or float metres, got dtype {img.dtype}")
    if img.size and (img.min() < 0 or img.max() > np.iinfo(np.uint16).max):
        raise ValueError(f"{file}: expected 16-bit depth counts (0-65535), got values {img.min()}-{img.max()}")
    return img.astype(np.uint16)


def read_image_depth(file: Path) -> np.ndarray:
    try:
        with Image.open(file) as im:
            img, mode = np.asarray(im), im.mode
    except FileNotFoundError as err:
        raise ValueError(f"{file}: listed in cameras.json but missing") from err
    except (OSError, Image.DecompressionBombError) as err:
        raise ValueError(f"{file}: expected a 16-bit depth PNG or float TIFF, could not read it ({err})") from err
    if img.ndim != 2:
        raise ValueError(f"{file}: expected a single-channel 16-bit depth PNG, got {img.shape[2]} channels "
                         f"({mode}, a colour or grey-alpha picture; save the raw depth instead)")
    return img


def read_npy_depth(file: Path) -> np.ndarray:
    try:
        img = np.load(file, allow_pickle=False)
    except FileNotFoundError as err:
        raise ValueError(f"{file}: listed in cameras.json but missing") from err
    except (OSError, ValueError, EOFError) as err:
        raise ValueError(f"{file}: expected an (H, W) depth array in .npy format, could not read it ({err})") from err
    if img.ndim != 2:
        raise ValueError(f"{file}: expected an (H, W) depth array, got shape {img.shape}")
    return img


def check_memory(where: str, frame_bytes: int, frames: int, remedy: str, available: int | None = None) -> None:
    """Refuse, before minutes of decoding, a clip that cannot fit in the memory free now (it is held whole)."""
    if available is None:
        try:
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):  # not on every platform
            return
    need = 2 * frame_bytes * frames  # decoded frames plus the clip's stacked copy
    if need > available:
        raise ValueError(f"{where}: {frames} frames of {frame_bytes / 1e6:.1f} MB need ~{need / 1e9:.1f} GB, more than "
                         f"the {available / 1e9:.1f} GB free; {remedy}")


def recording_from_dataset(data_dir: Path, index: int = 0, split: str | None = "test") -> Recording:
    """Export one generated trajectory (its stored noisy depth and poses) as a recording."""
    from ..data.shards import data_set_shards, list_examples, open_h5, read_trajectory

    shards = data_set_shards(data_dir)
    if index < 0:
        raise ValueError(f"index: expected a trajectory number >= 0, got {index}")
    total = 0
    for shard in shards:
        examples = list_examples(shard, split)
        if index - total < len(examples):
            scene_key, traj_key, n = examples[index - total]
            with open_h5(shard) as f:
                rec = read_trajectory(f, scene_key, traj_key, slice(0, n))
            return Recording.from_metres(rec["depth"], rec["K"], rec["T_world_cams"])
        total += len(examples)
    raise ValueError(f"{data_dir}: index {index} is out of range: split {split} holds {total} trajectories "
                     f"(indices 0..{total - 1})" if total else f"{data_dir}: split {split} holds no trajectories")
