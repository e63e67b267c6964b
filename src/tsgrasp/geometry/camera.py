"""Pinhole depth camera in the OpenCV convention: x right, y down, z forward (metres).

Pixel ``(u, v)`` has its centre at integer coordinates: ``u = fx·x/z + cx``, ``v = fy·y/z + cy``, with
``u`` the column and ``v`` the row of the depth image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _backend as B
from ._backend import Array
from .se3 import check_shape


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of a depth camera of ``width × height`` pixels."""

    width: int
    """Image width in pixels."""
    height: int
    """Image height in pixels."""
    fx: float
    """Focal length along u, pixels."""
    fy: float
    """Focal length along v, pixels."""
    cx: float
    """Principal point u, pixels."""
    cy: float
    """Principal point v, pixels."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.fx) and math.isfinite(self.fy)):
            raise ValueError(f"focal lengths must be positive and finite, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_deg: float) -> PinholeCamera:
        """Square-pixel camera with vertical field of view ``fov_y_deg`` and a centred principal point."""
        if not 0 < fov_y_deg < 180:
            raise ValueError(f"fov_y_deg must be in (0, 180), got {fov_y_deg}")
        f = height / 2 / math.tan(math.radians(fov_y_deg) / 2)
        return cls(width, height, f, f, (width - 1) / 2, (height - 1) / 2)

    @classmethod
    def from_matrix(cls, K: Array, width: int, height: int) -> PinholeCamera:
        """From a 3x3 intrinsic matrix ``K``."""
        K = B.to_numpy(K)
        check_shape(K, (3, 3), "K")
        if K.ndim != 2:
            raise ValueError(f"K: expected shape (3, 3), got {K.shape}")
        return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def pixel_rays(self) -> np.ndarray:
        """Ray directions ``(H, W, 3)`` with z = 1, one per pixel centre."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], axis=-1)

    def depth_to_points(self, depth: Array, z_min: float = 0.0, z_max: float = math.inf,
                        return_pixels: bool = False) -> Array | tuple[Array, Array]:
        """Back-project a float depth image ``(H, W)`` in metres to camera-frame points ``(M, 3)``.

        Pixels with depth 0, NaN, inf, ``<= z_min`` or ``> z_max`` are dropped: they never become
        points. Integer depth images must be converted first (see ``depth_from_uint16``) because their
        unit is ambiguous. With ``return_pixels`` also returns the ``(M, 2)`` integer ``(u, v)`` of each point.
        """
        self.check_depth(depth)
        valid = (depth > z_min) & (depth <= z_max) & (depth == depth) & (depth != math.inf)
        if B.is_torch(depth):
            import torch

            vs, us = torch.nonzero(valid, as_tuple=True)
            z = depth[vs, us]
            pts = torch.stack([(us - self.cx) / self.fx * z, (vs - self.cy) / self.fy * z, z], dim=-1)
            pix = torch.stack([us, vs], dim=-1)
        else:
            vs, us = np.nonzero(valid)
            z = depth[vs, us]
            pts = np.stack([(us - self.cx) / self.fx * z, (vs - self.cy) / self.fy * z, z], axis=-1)
            pix = np.stack([us, vs], axis=-1)
        return (pts, pix) if return_pixels else pts

    def check_depth(self, depth: Array) -> None:
        """Raise ``ValueError`` unless ``depth`` is a float ``(H, W)`` image matching this camera."""
        if tuple(depth.shape) != (self.height, self.width):
            raise ValueError(
                f"depth: expected shape (H, W) = ({self.height}, {self.width}) to match the intrinsics, "
                f"got {tuple(depth.shape)}"
            )
        floating = depth.is_floating_point() if B.is_torch(depth) else np.issubdtype(depth.dtype, np.floating)
        if not floating:
            raise ValueError(
                f"depth: expected float metres, got dtype {depth.dtype}; convert integer depth with "
                "depth_from_uint16(depth, unit) first"
            )

    def project(self, points_cam: Array) -> tuple[Array, Array]:
        """Project camera-frame points ``(..., N, 3)`` to continuous pixels ``(..., N, 2)`` and depths ``(..., N)``.

        Points at or behind the camera (z <= 0) get NaN pixels.
        """
        check_shape(points_cam, (3,), "points_cam")
        z = points_cam[..., 2]
        zs = B.where(z > 0, z, float("nan"))
        u = self.fx * points_cam[..., 0] / zs + self.cx
        v = self.fy * points_cam[..., 1] / zs + self.cy
        return B.stack([u, v], axis=-1), z


def depth_from_uint16(depth: np.ndarray, unit: float) -> np.ndarray:
    """Integer depth (0 = no return) → float32 metres; ``unit`` is metres per count (1e-3 for millimetres)."""
    depth = np.asarray(depth)
    if not np.issubdtype(depth.dtype, np.integer):
        raise ValueError(f"depth: expected an integer image, got dtype {depth.dtype}")
    if not unit > 0:
        raise ValueError(f"unit must be positive metres per count, got {unit}")
    return depth.astype(np.float32) * np.float32(unit)


def depth_to_uint16(depth_m: np.ndarray, unit: float) -> np.ndarray:
    """Float metres → uint16 counts of ``unit`` metres, invalid (NaN, inf, <= 0, out of range) → 0."""
    counts = np.round(np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0, posinf=0.0) / unit)
    counts[(counts <= 0) | (counts > np.iinfo(np.uint16).max)] = 0
    return counts.astype(np.uint16)


SPACING_SAMPLE = 2000
"""Points whose neighbours :func:`angular_spacing` measures (a strided sample; the tree holds them all)."""
SPACING_NEIGHBOUR = 4
"""Which neighbour's distance :func:`angular_spacing` takes: the 4th nearest grows as one over the square root
of the density when points are dropped at random (a quarter kept: x2.2 on a pixel grid); the nearest does not
(x1.03: most points keep one of their four pixel neighbours)."""


def angular_spacing(points_cam: np.ndarray) -> float:
    """Median over a strided sample of a frame's camera-frame points ``(P, 3)`` of the distance to each one's
    4th nearest other point divided by its range, radians: how finely the frame samples what it sees,
    whatever the distance (a full pixel grid: about one pixel's angle; the training frames of the CPU presets,
    12 000 points inside the workspace: 3.6-5.2 mrad; at 3 000 points ~7.7). NaN for four points or fewer."""
    from scipy.spatial import cKDTree

    points = np.asarray(points_cam, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_cam: expected shape (P, 3), got {points.shape}")
    if len(points) <= SPACING_NEIGHBOUR:
        return math.nan
    sample = points[:: max(1, len(points) // SPACING_SAMPLE)]
    dist, _ = cKDTree(points).query(sample, k=SPACING_NEIGHBOUR + 1)  # the first is the point itself
    rng = np.linalg.norm(sample, axis=1)
    ok = rng > 0
    return float(np.median(dist[ok, -1] / rng[ok])) if ok.any() else math.nan
