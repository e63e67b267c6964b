"""Recorded depth videos: a directory of 16-bit PNGs + ``cameras.json``, or a single ``.npz``.

Directory form (readable by any image tool; depth in millimetres, 0 = no return)::

    clip/
      cameras.json   {"format": "tsgrasp-recording", "version": 1, "depth_unit": 0.001,
                      "intrinsics": {"width", "height", "fx", "fy", "cx", "cy"},
                      "frames": [{"depth": "depth/000000.png", "stamp": 0.0, "T_world_cam": [[4x4]]}, ...]}
      depth/000000.png ...

``.npz`` form: ``depth (T, H, W) uint16``, ``K (3, 3)``, ``T_world_cams (T, 4, 4)``, ``stamps (T,)``,
``depth_unit ()``. Both are written atomically (temp name, then rename).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from ..atomic import atomic_path
from ..geometry import depth_to_uint16

FORMAT = "tsgrasp-recording"


@dataclass
class Recording:
    """A depth video: ``T`` frames of ``(H, W)`` integer depth, one intrinsic matrix, poses and stamps."""

    depth: np.ndarray  # (T, H, W) uint16 counts of depth_unit
    K: np.ndarray  # (3, 3)
    T_world_cams: np.ndarray  # (T, 4, 4)
    stamps: np.ndarray  # (T,) seconds
    depth_unit: float = 0.001

    def __post_init__(self) -> None:
        n = len(self.depth)
        if self.depth.ndim != 3 or self.T_world_cams.shape != (n, 4, 4) or self.stamps.shape != (n,):
            raise ValueError(f"Recording: expected depth (T, H, W), T_world_cams (T, 4, 4), stamps (T,); got "
                             f"{self.depth.shape}, {self.T_world_cams.shape}, {self.stamps.shape}")
        if self.K.shape != (3, 3):
            raise ValueError(f"Recording: expected K of shape (3, 3), got {self.K.shape}")

    def __len__(self) -> int:
        return len(self.depth)

    def frames(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
        """``(depth, K, T_world_cam, stamp)`` per frame, ready for ``GraspDetector.push``."""
        for i in range(len(self)):
            yield self.depth[i], self.K, self.T_world_cams[i], float(self.stamps[i])

    @classmethod
    def from_metres(cls, depth_m: np.ndarray, K: np.ndarray, T_world_cams: np.ndarray,
                    stamps: np.ndarray | None = None, depth_unit: float = 0.001) -> Recording:
        stamps = np.arange(len(depth_m), dtype=float) / 10 if stamps is None else np.asarray(stamps, float)
        return cls(depth_to_uint16(depth_m, depth_unit), np.asarray(K, float), np.asarray(T_world_cams, float),
                   stamps, depth_unit)


def write_recording(rec: Recording, path: Path) -> Path:
    """Write ``rec`` to ``path``: a ``.npz`` file if the name ends so, else a PNG directory."""
    path = Path(path)
    if path.suffix == ".npz":
        with atomic_path(path) as tmp:
            np.savez_compressed(tmp, depth=rec.depth, K=rec.K, T_world_cams=rec.T_world_cams, stamps=rec.stamps,
                                depth_unit=np.float64(rec.depth_unit))
        return path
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
    meta = {"format": FORMAT, "version": 1, "depth_unit": rec.depth_unit,
            "intrinsics": {"width": w, "height": h, "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]},
            "frames": frames}
    (tmp / "cameras.json").write_text(json.dumps(meta, indent=1))
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
    return path


def read_recording(path: Path) -> Recording:
    """Read either form; errors name the missing file or key."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"recording {path} does not exist (expected a directory with cameras.json or a .npz)")
    if path.is_file():
        with np.load(path) as z:
            missing = {"depth", "K", "T_world_cams", "stamps"} - set(z.files)
            if missing:
                raise ValueError(f"{path}: expected arrays depth, K, T_world_cams, stamps; missing {sorted(missing)}")
            return Recording(z["depth"], z["K"], z["T_world_cams"], z["stamps"], float(z.get("depth_unit", 0.001)))
    meta_path = path / "cameras.json"
    if not meta_path.exists():
        raise ValueError(f"{path}: expected a cameras.json beside the depth PNGs")
    meta = json.loads(meta_path.read_text())
    intr = meta["intrinsics"]
    K = np.array([[intr["fx"], 0, intr["cx"]], [0, intr["fy"], intr["cy"]], [0, 0, 1.0]])
    depth = []
    for f in meta["frames"]:
        img = np.asarray(Image.open(path / f["depth"]))
        if img.shape != (intr["height"], intr["width"]):
            raise ValueError(f"{path / f['depth']}: expected {intr['width']}x{intr['height']} like the intrinsics, "
                             f"got {img.shape[1]}x{img.shape[0]}")
        if not np.issubdtype(img.dtype, np.integer):
            raise ValueError(f"{path / f['depth']}: expected a 16-bit depth PNG, got dtype {img.dtype}")
        depth.append(img.astype(np.uint16))
    return Recording(np.stack(depth), K, np.array([f["T_world_cam"] for f in meta["frames"]], dtype=float),
                     np.array([f["stamp"] for f in meta["frames"]], dtype=float), float(meta.get("depth_unit", 0.001)))


def recording_from_dataset(data_dir: Path, index: int = 0, split: str | None = "test") -> Recording:
    """Export one generated trajectory (its stored noisy depth and poses) as a recording."""
    import h5py

    from ..data.shards import list_examples, read_trajectory

    for shard in sorted((Path(data_dir) / "shards").glob("shard-*.h5")):
        examples = list_examples(shard, split)
        if index < len(examples):
            scene_key, traj_key, n = examples[index]
            with h5py.File(shard) as f:
                rec = read_trajectory(f, scene_key, traj_key, slice(0, n))
            return Recording.from_metres(rec["depth"], rec["K"], rec["T_world_cams"])
        index -= len(examples)
    raise ValueError(f"{data_dir} has fewer trajectories than requested (split {split})")
