"""The TUM RGB-D layout as a clip: the format of the TUM, ETH3D SLAM and ICL-NUIM benchmarks and of the
trajectories SLAM systems and ``evo`` write.

    sequence/
      depth.txt          "timestamp depth/<file>.png" per line, "#" comments
      depth/*.png        16-bit depth, ``depth_factor`` counts per metre (5000 in these data sets)
      groundtruth.txt    "timestamp tx ty tz qx qy qz qw" per line: the camera's optical frame in the world
      calibration.txt    (ETH3D) "fx fy cx cy"

Poses are interpolated at each depth stamp (linear translation, slerp); a frame farther than ``max_gap`` from
every trajectory sample, or outside the trajectory, is skipped with a warning saying how many. A trajectory
estimated by SLAM (ORB-SLAM's ``CameraTrajectory.txt``, ``evo`` output) replaces the ground truth with
``--tum.trajectory``. Intrinsics: ``--tum.intrinsics``, else ``calibration.txt``, else the TUM camera a
``freiburg1/2/3`` directory name selects (its colour camera's, as depth is registered to colour).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import resolve_inside
from .checks import check_pixel_intrinsics, pinhole_matrix
from .recording import Recording, build, check_memory, read_depth_file
from .tf import TfTree

log = logging.getLogger(__name__)

TUM_CAMERAS = {"freiburg1": (517.3, 516.5, 318.6, 255.3), "freiburg2": (520.9, 521.0, 325.1, 249.7),
               "freiburg3": (535.4, 539.2, 320.1, 247.6)}
"""fx, fy, cx, cy of the TUM sequences' colour cameras (pixels), to which their depth is registered."""


@dataclass(frozen=True)
class TumConfig:
    """How to read a TUM RGB-D layout (``tsgrasp stream SEQUENCE``); every default is the benchmarks'."""

    trajectory: Path | None = None
    """Camera poses, "timestamp tx ty tz qx qy qz qw" lines (default: the sequence's groundtruth.txt), e.g. a SLAM
    system's estimate."""
    intrinsics: tuple[float, float, float, float] | None = None
    """fx fy cx cy in pixels; default: calibration.txt, else the camera a freiburg1/2/3 directory name selects."""
    depth_factor: float = 5000.0
    """Depth counts per metre (5000: TUM, ETH3D, ICL-NUIM; 1000 for millimetre PNGs)."""
    max_gap: float = 0.05
    """Seconds from a depth frame to its nearest trajectory sample beyond which the frame is skipped."""
    every: int = 1
    """Keep every N-th listed depth frame (TUM's 30 Hz with --tum.every 3 gives 10 Hz)."""
    max_frames: int | None = None
    """Stop after this many frames."""

    def __post_init__(self) -> None:
        if not 0 < self.depth_factor < float("inf"):
            raise ValueError(f"depth_factor: expected positive counts per metre, got {self.depth_factor}")
        if not 0 <= self.max_gap < float("inf"):
            raise ValueError(f"max_gap: expected seconds >= 0, got {self.max_gap}")
        if self.every < 1 or (self.max_frames is not None and self.max_frames < 1):
            raise ValueError(f"every / max_frames: expected positive counts, got {self.every} / {self.max_frames}")
        check_pixel_intrinsics(self.intrinsics)

    def is_default(self) -> bool:
        return self == TumConfig()


def is_tum(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / "depth.txt").is_file()


def read_tum(path: Path, cfg: TumConfig = TumConfig()) -> Recording:
    """The depth frames of a TUM RGB-D layout with their interpolated poses; errors name the file and line."""
    path = Path(path)
    listing = read_lines(path / "depth.txt", 2)[:: cfg.every]
    traj_file = cfg.trajectory or path / "groundtruth.txt"
    if not Path(traj_file).is_file():
        raise ValueError(f"{path}: no camera trajectory: expected {traj_file} (timestamp tx ty tz qx qy qz qw "
                         "lines), or name one with --tum.trajectory")
    traj = np.array([[float(v) for v in row] for _, row in read_lines(Path(traj_file), 8)])
    if len(traj) == 0:
        raise ValueError(f"{traj_file}: holds no poses")
    tree = TfTree()
    for row in traj[np.argsort(traj[:, 0], kind="stable")]:
        tree.add_sample("world", "camera", row[0], row[4:8], row[1:4])
    times = np.sort(traj[:, 0])
    kept, poses, stamps = [], [], []
    for n, (line, (stamp, name)) in enumerate(listing):
        t = float(stamp)
        nearest = np.min(np.abs(times - t))
        T = tree.lookup("world", "camera", t, cfg.max_gap) if nearest <= cfg.max_gap else None
        if T is not None:
            kept.append((line, resolve_inside(path, name, f"{path / 'depth.txt'}:{line}")))
            poses.append(T)
            stamps.append(t)
        if cfg.max_frames is not None and len(kept) == cfg.max_frames:
            listing = listing[: n + 1]  # the frames looked at, for the count of those skipped
            break
    if not kept:
        raise ValueError(f"{path}: none of the {len(listing)} depth frames lies within {cfg.max_gap} s of a pose in "
                         f"{traj_file} (depth {listing[0][1][0]}-{listing[-1][1][0]} s, poses {times[0]:.6f}-"
                         f"{times[-1]:.6f} s)")
    if len(kept) < len(listing):
        log.warning("%s: %d of %d depth frames skipped: no pose in %s within %g s", path, len(listing) - len(kept),
                    len(listing), traj_file, cfg.max_gap)
    depth = read_depth_frames(path, kept)
    K = camera_matrix(path, cfg.intrinsics)
    return build(path, depth, K, np.stack(poses), np.array(stamps), 1.0 / cfg.depth_factor)


def read_lines(file: Path, fields: int) -> list[tuple[int, list[str]]]:
    """``(line number, fields)`` of a TUM text file, comments and blank lines left out."""
    rows = []
    for n, raw in enumerate(file.read_text().splitlines(), start=1):
        text = raw.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.split()[:fields]
        numeric = parts[:1] if fields == 2 else parts  # depth.txt: a stamp and a file name
        if len(parts) < fields or not all(is_number(v) for v in numeric):
            what = "a stamp and a file" if fields == 2 else "numbers"
            raise ValueError(f"{file}:{n}: expected {fields} fields ({what}), got {raw.strip()!r}")
        rows.append((n, parts))
    if not rows:
        raise ValueError(f"{file}: holds no entries")
    return rows


def is_number(text: str) -> bool:
    try:
        return np.isfinite(float(text))
    except ValueError:
        return False


def read_depth_frames(root: Path, listed: list[tuple[int, Path]]) -> np.ndarray:
    """``(T, H, W)`` counts of the listed files; one size for all, and room for them in memory."""
    first = read_listed_depth(listed[0][1], listed[0][0], root)
    check_memory(f"{root}", first.nbytes, len(listed), "keep fewer with --tum.every N or --tum.max-frames N")
    depth = np.empty((len(listed), *first.shape), np.uint16)
    depth[0] = first
    for k, (line, file) in enumerate(listed[1:], start=1):
        img = read_listed_depth(file, line, root)
        if img.shape != first.shape:
            raise ValueError(f"{file}: {img.shape[1]}x{img.shape[0]} depth, but {listed[0][1].name} is "
                             f"{first.shape[1]}x{first.shape[0]}; expected one size for the whole sequence")
        depth[k] = img
    return depth


def read_listed_depth(file: Path, line: int, root: Path) -> np.ndarray:
    """A listed depth PNG as ``(H, W)`` uint16 counts; a missing or non-16-bit file is named with its line."""
    if not file.is_file():
        raise ValueError(f"{root / 'depth.txt'}:{line}: lists {file.name}, which is missing")
    img = read_depth_file(file, None)
    if not np.issubdtype(img.dtype, np.integer):
        raise ValueError(f"{file}: expected a 16-bit depth PNG, got dtype {img.dtype}")
    return img


def camera_matrix(path: Path, intrinsics: tuple[float, float, float, float] | None) -> np.ndarray:
    if intrinsics is None:
        intrinsics = read_calibration(path) or camera_from_name(path)
    if intrinsics is None:
        raise ValueError(f"{path}: no intrinsics: pass --tum.intrinsics FX FY CX CY (a calibration.txt 'fx fy cx cy' "
                         "or a freiburg1/2/3 directory name gives them)")
    return pinhole_matrix(intrinsics)


def read_calibration(path: Path) -> tuple[float, float, float, float] | None:
    file = path / "calibration.txt"
    if not file.is_file():
        return None
    fx, fy, cx, cy = (float(v) for v in read_lines(file, 4)[0][1])
    return fx, fy, cx, cy


def camera_from_name(path: Path) -> tuple[float, float, float, float] | None:
    match = re.search(r"freiburg[123]", Path(path).resolve().name)
    if match is None:
        return None
    log.info("%s: intrinsics of TUM's %s camera", path, match.group())
    return TUM_CAMERAS[match.group()]
