"""One point cloud or one depth image as a one-frame clip: ``tsgrasp stream scene.ply``, ``tsgrasp stream
depth.png --intrinsics FX FY CX CY``, the first thing to try on a scene of one's own.

A lone file has no camera pose. The shipped models were trained in the generator's tabletop world (z up, the
table top at z = 0, the scene around the origin) and crop each frame to a box in it, so by default the frame is
*levelled* (:func:`level_on_table`): the table plane is fitted to its points at any tilt and the world placed on
it, with its origin where the optical axis meets the table (where a camera aimed at a scene points). Where no
table is found (or ``--no-level``) the world is the camera's frame: the tabletop workspace is then left out and
the support-plane fit considers planes of any orientation (:func:`single_file_detector_config`). A 4-frame model
given one frame sees one view, where TSGrasp-1 is the better model (``reports/still-window/``).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np

from ..geometry.plane import SupportFitConfig, fit_support_plane
from .checks import pinhole_matrix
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
    K = pinhole_matrix(intrinsics)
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


def level_on_table(points_cam: np.ndarray, box: tuple[float, ...] | None = None,
                   max_reach: float = 10.0) -> np.ndarray | None:
    """``T_world_cam (4, 4)`` of a tabletop world for one frame's camera-frame points ``(P, 3)``: z along the
    normal of the table plane fitted at any tilt (``geometry.plane``), origin where the optical axis meets it
    (within ``max_reach`` metres; else below the points' centroid), x the camera's x laid into the plane, or with
    a crop ``box`` (x, y, z minima, then maxima) turned about z so that the box holds the most of the table: in
    training the box lies on the table, and a box whose corners hang over its edges crops another scene. None
    where no plane is found or the camera is not above it."""
    points_cam = np.asarray(points_cam, dtype=np.float64)
    plane = fit_support_plane(points_cam)  # oriented with the camera above: height = n . x + d, d at the camera
    if plane is None or not plane[3] > 0:
        return None
    n, d = plane[:3] / np.linalg.norm(plane[:3]), plane[3] / np.linalg.norm(plane[:3])
    along = -d / n[2] if n[2] < 0 else np.inf  # where the optical axis (0, 0, t) reaches height 0
    if along <= max_reach:
        origin = np.array([0.0, 0.0, along])
    else:  # a view along or above the table: the centroid's foot on it
        centroid = points_cam.mean(0)
        origin = centroid - (centroid @ n + d) * n
    x = np.eye(3)[0] - n[0] * n if abs(n[0]) < 0.9 else np.eye(3)[1] - n[1] * n
    x /= np.linalg.norm(x)
    T_cam_world = np.eye(4)
    T_cam_world[:3, :3] = np.stack([x, np.cross(n, x), n], axis=1)
    T_cam_world[:3, 3] = origin
    T_world_cam = np.linalg.inv(T_cam_world)
    if box is None:
        return T_world_cam
    table = points_cam[np.abs(points_cam @ n + d) < SupportFitConfig().inlier_distance]
    table_xy = (table @ T_world_cam[:3, :3].T + T_world_cam[:3, 3])[:, :2]
    return yaw_about_z(most_inside_yaw(table_xy, box)) @ T_world_cam


def most_inside_yaw(xy: np.ndarray, box: tuple[float, ...], step_deg: float = 3.0) -> float:
    """The turn about z (radians, in [0, pi), the smallest of equals) after which ``box``'s x-y rectangle holds
    the most of the points ``xy (N, 2)``."""
    xy = xy[np.random.default_rng(0).integers(0, len(xy), 4096)] if len(xy) > 4096 else xy
    angles = np.radians(np.arange(0.0, 180.0, step_deg))
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    u, v = c * xy[:, 0] + s * xy[:, 1], -s * xy[:, 0] + c * xy[:, 1]  # the points in the turned world
    inside = (u >= box[0]) & (u <= box[3]) & (v >= box[1]) & (v <= box[4])
    return float(angles[np.argmax(inside.sum(1))])


def yaw_about_z(angle: float) -> np.ndarray:
    """``T_turned_world (4, 4)``: world points expressed in axes turned by ``angle`` about z."""
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:2, :2] = [[c, s], [-s, c]]
    return T


def level_clip(clip: Recording | PointClip, box: tuple[float, ...] | None = None
               ) -> tuple[Recording | PointClip, bool]:
    """A lone frame's clip with its pose from :func:`level_on_table` (turned to fit ``box``), and whether a table
    was found (else the clip as it was, in its camera's frame)."""
    points = (clip if isinstance(clip, PointClip) else PointClip.from_recording(clip)).points[0]
    T_world_cam = level_on_table(points, box)
    if T_world_cam is None:
        log.warning("no table plane found in the lone frame: its points stay in the camera's frame, uncropped")
        return clip, False
    log.info("levelled the lone frame on the table plane fitted to it: the camera %.2f m above it",
             T_world_cam[2, 3])
    return dataclasses.replace(clip, T_world_cams=T_world_cam[None]), True


def single_file_detector_config(cfg: DetectorConfig) -> DetectorConfig:
    """``cfg`` for a lone frame left in its camera's frame: the support plane fitted at any orientation (its pose
    says nothing about up). The training workspace, a box in the table's frame, is left out by the caller
    (``stream.run.detector_for(..., training_workspace=False)``); a workspace ``cfg`` sets is kept."""
    return dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, support_up="any"))
