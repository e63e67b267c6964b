"""One point cloud or one depth image as a one-frame clip: ``tsgrasp stream scene.ply``, ``tsgrasp stream
depth.png --intrinsics FX FY CX CY``, the first thing to try on a scene of one's own.

A lone file has no camera pose, so its frame is its camera's (``T_world_cam`` the identity) and two things the
shipped models' tabletop world gives a clip are unknown: where the table is (the training workspace is a box in
the table's frame, so it is left out: ``single_file_detector_config``) and which way is up (the support-plane
fit then considers planes of any orientation, ``SelectionConfig.support_up = "any"``). A 4-frame model given
one frame sees one view, where TSGrasp-1 is the better model (``reports/still-window/``).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np

from .clouds import PointClip, read_cloud
from .detector import DetectorConfig
from .recording import DEPTH_SUFFIXES, Recording, build, build_from_metres, default_unit, read_depth_file

log = logging.getLogger(__name__)

CLOUD_FILE_SUFFIXES = (".ply", ".pcd", ".npy")
"""Suffixes of a lone cloud (``stream.clouds.read_cloud``: camera-frame x, y, z in metres)."""


def is_single_file(path: Path) -> bool:
    """Whether ``path`` is a lone cloud or depth image rather than a clip (a ``.npz`` clip is a file too)."""
    path = Path(path)
    return path.is_file() and path.suffix.lower() in set(CLOUD_FILE_SUFFIXES) | set(DEPTH_SUFFIXES)


def read_single(path: Path, intrinsics: tuple[float, float, float, float] | None = None,
                depth_unit: float | None = None) -> Recording | PointClip:
    """``path`` as a one-frame clip at stamp 0 with the identity pose: with ``intrinsics`` (fx, fy, cx, cy in
    pixels) a depth image (16-bit counts of ``depth_unit``, default millimetres, or float metres in a TIFF or
    ``.npy``), without them a point cloud (PLY, PCD, ``.npy``). Errors name the file and what was expected."""
    path = Path(path)
    suffix = path.suffix.lower()
    if intrinsics is None:
        if suffix not in CLOUD_FILE_SUFFIXES:
            clouds = ", ".join(CLOUD_FILE_SUFFIXES)
            raise ValueError(f"{path}: a lone depth image needs its camera's intrinsics, --intrinsics FX FY CX CY "
                             f"(pixels); without them a lone file is read as a point cloud ({clouds})")
        if suffix == ".npy":
            refuse_depth_like_npy(path)
        points = read_cloud(path)
        if not len(points):
            raise ValueError(f"{path}: expected a point cloud with at least one finite point, got none")
        return PointClip([points], np.eye(4)[None], np.zeros(1))
    if suffix not in DEPTH_SUFFIXES:
        raise ValueError(f"{path}: --intrinsics describe a depth image ({', '.join(sorted(DEPTH_SUFFIXES))}), got "
                         f"{suffix or 'no suffix'}; drop --intrinsics for a point cloud")
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    depth = read_depth_file(path, None)
    pose, stamp = np.eye(4)[None], np.zeros(1)
    if np.issubdtype(depth.dtype, np.floating):
        return build_from_metres(path, depth[None], K, pose, stamp)
    return build(path, depth[None], K, pose, stamp, default_unit(path, depth_unit))


def refuse_depth_like_npy(path: Path) -> None:
    """A lone ``.npy`` without intrinsics is read as a cloud; one that looks like depth (integer counts, or a
    wide 2-D image) would be read as nonsense points, so it is refused with what to do instead."""
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise ValueError(f"{path}: expected a point cloud array in .npy format, could not read it ({err})") from err
    integer = arr.dtype.names is None and np.issubdtype(arr.dtype, np.integer)
    if integer or (arr.ndim == 2 and arr.shape[1] > 8):
        raise ValueError(f"{path}: looks like depth ({arr.dtype} array of shape {arr.shape}), not a point cloud; "
                         "give --intrinsics FX FY CX CY to read one depth image, or save x, y, z as (P, 3) floats")


def check_intrinsics(intrinsics: tuple[float, float, float, float] | None) -> None:
    """Refuse focal lengths that are not positive and principal points that are not finite. Raises ``ValueError``."""
    if intrinsics is None:
        return
    fx, fy, cx, cy = intrinsics
    if not (0 < fx < np.inf and 0 < fy < np.inf and np.isfinite(cx) and np.isfinite(cy)):
        raise ValueError(f"intrinsics: expected positive focal lengths fx fy and finite cx cy in pixels, got "
                         f"{tuple(intrinsics)}")


def single_file_detector_config(cfg: DetectorConfig) -> DetectorConfig:
    """``cfg`` for a lone file's frame: no world-frame workspace unless one was given (the table's frame is not
    known) and the support plane fitted at any orientation (nor is up)."""
    if cfg.workspace is None:
        log.info("a lone file has no camera pose: its points are not cropped to the tabletop workspace, and the "
                 "table plane is looked for at any orientation")
    return dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, support_up="any"))
