"""Depth rendering with embree ray casting (pure pip, no GL context) and the default depth-noise model.

The default camera is 300 × 300 pixels with a 30° vertical field of view, as in the paper's renderer. Seen
from 1.5–2.5 m it frames the 1.0 × 1.2 m table; objects cover roughly a quarter of the pixels, so a frame
yields ~60–80 k valid points, more than the 45 000 kept per frame: resolution beyond that adds rendering
time but not points, because the kept points are sampled uniformly from the valid pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..geometry import PinholeCamera


@dataclass(frozen=True)
class RenderConfig:
    """Camera and sensor-noise settings for synthetic depth."""

    width: int = 300
    """Image width, pixels."""
    height: int = 300
    """Image height, pixels."""
    fov_y_deg: float = 30.0
    """Vertical field of view, degrees."""
    noise_std: float = 0.001
    """Std of Gaussian depth noise on valid pixels, metres."""
    noise_clip: float = 0.005
    """Noise is clipped to ±this, metres."""
    z_max: float = 6.0
    """Returns beyond this are dropped (uint16 at 0.1 mm holds up to 6.55 m)."""

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image must be at least 8x8, got {self.width}x{self.height}")
        if self.noise_std < 0 or self.noise_clip < 0:
            raise ValueError("noise_std and noise_clip must be >= 0")

    @property
    def camera(self) -> PinholeCamera:
        return PinholeCamera.from_fov(self.width, self.height, self.fov_y_deg)


class RayScene:
    """A world-frame mesh as an embree scene, built once and cast at by every frame of a scene.

    Rays go straight to embree with the pixel directions of ``PinholeCamera.pixel_rays`` (z = 1 in the camera
    frame), so the hit distance along a ray *is* the depth: no hit points or normalisation are computed, which
    made trimesh's ``intersects_location`` 3x slower for depth. Coordinates are shifted to the mesh's lowest
    corner first (float32 precision, as trimesh does).
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        from embreex import mesh_construction, rtcore_scene

        self.origin = np.asarray(mesh.vertices, dtype=np.float64).min(axis=0)
        self.scene = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(self.scene, (mesh.vertices - self.origin).astype(np.float32),
                                       np.asarray(mesh.faces, dtype=np.int32))

    def depth(self, camera: PinholeCamera, T_world_cam: np.ndarray, z_max: float = np.inf) -> np.ndarray:
        """Noise-free depth ``(H, W)`` float32 metres seen from ``T_world_cam``; 0 where no surface is hit."""
        R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
        dirs = (camera.pixel_rays().reshape(-1, 3) @ R.T).astype(np.float32)
        origins = np.broadcast_to((t - self.origin).astype(np.float32), dirs.shape)
        hit = self.scene.run(np.ascontiguousarray(origins), dirs, output=1)
        depth = np.where(hit["geomID"] >= 0, hit["tfar"], 0).astype(np.float32)
        depth[depth > z_max] = 0.0
        return depth.reshape(camera.height, camera.width)


def render_depth(mesh: trimesh.Trimesh | RayScene, camera: PinholeCamera, T_world_cam: np.ndarray,
                 z_max: float = np.inf) -> np.ndarray:
    """Noise-free depth ``(H, W)`` float32 metres of ``mesh`` (world frame); 0 where no surface is hit."""
    scene = mesh if isinstance(mesh, RayScene) else RayScene(mesh)
    return scene.depth(camera, T_world_cam, z_max)


def add_depth_noise(depth: np.ndarray, rng: np.random.Generator, std: float, clip: float) -> np.ndarray:
    """Gaussian noise clipped to ±``clip`` on valid pixels only; empty pixels stay empty.

    (The original also noised empty pixels, creating points a few millimetres from the camera.)
    """
    noisy = depth.copy()
    valid = depth > 0
    noisy[valid] += np.clip(rng.normal(0.0, std, size=int(valid.sum())), -clip, clip).astype(depth.dtype)
    noisy[valid & (noisy <= 0)] = 0.0
    return noisy


def render_trajectory(mesh: trimesh.Trimesh | RayScene, T_world_cams: np.ndarray, rng: np.random.Generator,
                      cfg: RenderConfig = RenderConfig()) -> np.ndarray:
    """Noisy depth frames ``(T, H, W)`` float32 metres for poses ``T_world_cams (T, 4, 4)`` (pass a
    ``RayScene`` to reuse one scene's ray structure across trajectories)."""
    cam = cfg.camera
    scene = mesh if isinstance(mesh, RayScene) else RayScene(mesh)
    return np.stack([
        add_depth_noise(scene.depth(cam, T, cfg.z_max), rng, cfg.noise_std, cfg.noise_clip)
        for T in T_world_cams
    ])


def sample_points(points: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Exactly ``n`` of ``points (M, 3)`` without replacement, and a ``(n,)`` mask of real (non-padding) rows.

    With fewer than ``n`` points all are kept and the rest is padded by repeating random ones (mask False):
    duplicates fall in voxels that already exist, so the sparse tensor keeps the same sites.
    """
    m = len(points)
    if m >= n:
        return points[rng.choice(m, size=n, replace=False)], np.ones(n, dtype=bool)
    if m == 0:
        return np.zeros((n, 3), dtype=points.dtype), np.zeros(n, dtype=bool)
    pad = rng.choice(m, size=n - m, replace=True)
    order = rng.permutation(m)
    return np.concatenate([points[order], points[pad]]), np.arange(n) < m
