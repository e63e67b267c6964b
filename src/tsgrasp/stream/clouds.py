"""Recorded point-cloud videos, for sensors that deliver points rather than depth images (stereo pipelines,
lidar, ROS ``PointCloud2`` dumps): a directory of per-frame clouds beside ``cameras.json``::

    clip/
      cameras.json   {"format": "tsgrasp-recording", "version": 1,
                      "frames": [{"points": "points/000000.ply", "stamp": 0.0, "T_world_cam": [[4x4]]}, ...]}
      points/000000.ply ...

Each cloud holds its frame's points in that frame's camera coordinates (OpenCV axes: x right, y down,
z forward), in metres. PLY (ASCII or binary, as Open3D, PCL, CloudCompare and trimesh write it), PCD
(``ascii`` or ``binary``, fields x y z) and ``.npy`` (``(P, 3)``, x/y/z first of more channels, organised
``(H, W, C)``, or fields x, y, z of a structured array) are read; non-finite points (an organised cloud's holes)
are dropped, and a cloud with no points is a frame without grasps. :func:`write_point_clip` writes binary
little-endian PLY, atomically.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import resolve_inside
from .recording import FORMAT, Recording, check_clip_target, check_frames, read_json

log = logging.getLogger(__name__)

CLOUD_SUFFIXES = (".ply", ".pcd", ".npy")
PCD_TYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("I", 1): "<i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
             ("U", 1): "<u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8"}


@dataclass
class PointClip:
    """A point-cloud video: ``T`` camera-frame clouds of any sizes, poses and stamps."""

    points: list[np.ndarray]  # T arrays (P_i, 3) float32, metres, camera frame
    T_world_cams: np.ndarray  # (T, 4, 4)
    stamps: np.ndarray  # (T,) seconds

    def __post_init__(self) -> None:
        n = len(self.points)
        if self.T_world_cams.shape != (n, 4, 4) or self.stamps.shape != (n,):
            raise ValueError(f"PointClip: expected T_world_cams (T, 4, 4) and stamps (T,) for {n} clouds; got "
                             f"{self.T_world_cams.shape}, {self.stamps.shape}")
        for i, p in enumerate(self.points):
            if p.ndim != 2 or p.shape[1] != 3:
                raise ValueError(f"PointClip: cloud {i} has shape {p.shape}, expected (P, 3)")

    def __len__(self) -> int:
        return len(self.points)

    def frames(self) -> Iterator[tuple[np.ndarray, np.ndarray, float]]:
        """``(points_cam, T_world_cam, stamp)`` per frame, ready for ``GraspDetector.push_points``."""
        for i in range(len(self)):
            yield self.points[i], self.T_world_cams[i], float(self.stamps[i])

    @classmethod
    def from_recording(cls, rec: Recording) -> PointClip:
        """Each depth frame back-projected through the recording's K (zero depth = no point)."""
        from ..geometry import PinholeCamera

        h, w = rec.depth.shape[1:]
        cam = PinholeCamera.from_matrix(rec.K, w, h)
        points = [cam.depth_to_points(depth).astype(np.float32) for depth, *_ in rec.frames()]
        return cls(points, rec.T_world_cams.copy(), rec.stamps.copy())


def read_cloud(file: Path) -> np.ndarray:
    """``(P, 3)`` float32 points of a PLY, PCD or ``.npy`` file; errors name the file and what it should hold."""
    file = Path(file)
    if not file.exists():
        raise ValueError(f"{file}: listed in cameras.json but missing")
    readers = {".ply": read_ply, ".pcd": read_pcd, ".npy": read_npy}
    if file.suffix.lower() not in readers:
        raise ValueError(f"{file}: expected a point cloud ending in {', '.join(CLOUD_SUFFIXES)}, got "
                         f"{file.suffix or 'no suffix'}")
    try:
        points = readers[file.suffix.lower()](file)
    except (OSError, EOFError, KeyError, IndexError, TypeError, ValueError) as err:
        raise ValueError(f"{file}: expected a {file.suffix[1:].upper()} point cloud with x, y, z, could not read "
                         f"it ({err})") from err
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    return points[np.isfinite(points).all(1)]


def read_npy(file: Path) -> np.ndarray:
    """``(P, 3)`` points of a ``.npy``: a structured array with fields x, y, z (as ros_numpy and pypcd give a
    ``PointCloud2``), or plain ``(P, C)`` / organised ``(H, W, C)`` with ``C >= 3`` whose first three channels are
    x, y, z (further ones, such as intensity, are ignored)."""
    points = np.load(file, allow_pickle=False)
    if points.dtype.names is not None:
        if not {"x", "y", "z"} <= set(points.dtype.names):
            raise ValueError(f"expected fields x, y, z, got {list(points.dtype.names)}")
        return np.stack([points[a].reshape(-1) for a in "xyz"], axis=1)
    if points.ndim not in (2, 3) or points.shape[-1] < 3:
        raise ValueError(f"expected an array of shape (P, 3) (or (P, C) / (H, W, C) with x, y, z first), "
                         f"got {points.shape}")
    return points.reshape(-1, points.shape[-1])[:, :3]


def read_ply(file: Path) -> np.ndarray:
    import trimesh

    count, properties = vertex_header(file)
    if count == 0:
        return np.zeros((0, 3))  # a frame in which the sensor returned nothing: no grasps, not an error
    if count is not None and not {"x", "y", "z"} <= set(properties):
        raise ValueError(f"its vertex element has properties {properties}, not x, y, z")
    vertices = getattr(trimesh.load(file, process=False), "vertices", None)
    if vertices is None:
        raise ValueError("trimesh read it without vertices")
    return np.asarray(vertices)


def vertex_header(file: Path) -> tuple[int | None, list[str]]:
    """The PLY header's vertex count and property names (None, []: the header declares no vertex element)."""
    with open(file, "rb") as f:
        lines = f.read(1 << 16).split(b"end_header")[0].decode("ascii", errors="replace").splitlines()
    count, properties, in_vertex = None, [], False
    for words in (line.split() for line in lines):
        if words[:1] == ["element"] and len(words) >= 3:
            in_vertex = words[1] == "vertex"
            if in_vertex:
                count = int(words[2])
        elif in_vertex and words[:1] == ["property"] and len(words) >= 3:
            properties.append(words[-1])
    return count, properties


def read_pcd(file: Path) -> np.ndarray:
    """PCL's format: a text header up to ``DATA``, then the points as text or packed little-endian records."""
    header: dict[str, list[str]] = {}
    with open(file, "rb") as f:
        while "DATA" not in header:
            line = f.readline()
            if not line:
                raise ValueError("the header ends before its DATA line")
            words = line.decode("ascii", errors="replace").split()
            if words and not words[0].startswith("#"):
                header[words[0].upper()] = words[1:]
        body = f.read()
    fields = header.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(fields):
        raise ValueError(f"expected fields x, y, z, got {fields}")
    n = int(header["POINTS"][0]) if "POINTS" in header else int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
    kind = header["DATA"][0].lower()
    if kind == "ascii":
        rows = np.loadtxt(body.decode("ascii").splitlines(), ndmin=2)
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        columns = np.cumsum([0, *counts])
        return np.stack([rows[:n, columns[fields.index(a)]] for a in "xyz"], axis=1)
    if kind != "binary":
        raise ValueError(f"DATA {kind} is not read (save the cloud with DATA ascii or binary, e.g. "
                         "pcl_convert_pcd_ascii_binary in.pcd out.pcd 1)")
    sizes, types = header["SIZE"], header["TYPE"]
    counts = header.get("COUNT", ["1"] * len(fields))
    dtype = np.dtype([(f"{name}_{i}", PCD_TYPES[(t, int(s))], (int(c),))
                      for i, (name, s, t, c) in enumerate(zip(fields, sizes, types, counts, strict=True))])
    if len(body) < n * dtype.itemsize:
        raise ValueError(f"{n} points of {dtype.itemsize} bytes need {n * dtype.itemsize} bytes, the file holds "
                         f"{len(body)} (truncated?)")
    records = np.frombuffer(body[: n * dtype.itemsize], dtype=dtype)
    return np.stack([records[f"{a}_{fields.index(a)}"][:, 0] for a in "xyz"], axis=1)


def is_point_clip_meta(meta: dict) -> bool:
    frames = meta.get("frames") if isinstance(meta, dict) else None
    return isinstance(frames, list) and bool(frames) and isinstance(frames[0], dict) and "points" in frames[0]


def read_point_clip(path: Path, meta: dict | None = None) -> PointClip:
    """A point-cloud clip directory (``meta``: its parsed ``cameras.json``, if already read); every error names
    the file and what was expected there."""
    meta_path = Path(path) / "cameras.json"
    meta = read_json(meta_path) if meta is None else meta
    expected = ('expected {"frames": [{"points": file, "stamp": seconds, "T_world_cam": 4x4}, ...]} for a '
                "point-cloud clip")
    check_frames(meta_path, meta["frames"], "points", expected)
    points, poses, stamps = [], [], []
    for f in meta["frames"]:
        points.append(read_cloud(resolve_inside(path, f["points"], meta_path)))
        poses.append(f["T_world_cam"])
        stamps.append(f["stamp"])
    try:
        return PointClip(points, np.asarray(poses, dtype=float), np.asarray(stamps, dtype=float))
    except (ValueError, TypeError) as err:
        raise ValueError(f"{meta_path}: {err}") from err


def write_ply(file: Path, points: np.ndarray) -> None:
    points = np.ascontiguousarray(points, dtype="<f4")
    header = (f"ply\nformat binary_little_endian 1.0\ncomment tsgrasp point-cloud clip, camera frame, metres\n"
              f"element vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n")
    with open(file, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(points.tobytes())


def write_point_clip(clip: PointClip, path: Path) -> Path:
    """Write ``clip`` as a directory of binary PLY clouds + ``cameras.json``; an existing directory is replaced
    only if it is empty or an earlier clip."""
    path = Path(path)
    check_clip_target(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "points").mkdir(parents=True)
    frames = []
    for i, (points, T, stamp) in enumerate(clip.frames()):
        name = f"points/{i:06d}.ply"
        write_ply(tmp / name, points)
        frames.append({"points": name, "stamp": stamp, "T_world_cam": T.tolist()})
    (tmp / "cameras.json").write_text(json.dumps({"format": FORMAT, "version": 1, "frames": frames}, indent=1))
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
    return path
