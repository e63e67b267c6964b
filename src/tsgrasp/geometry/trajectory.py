"""Orbital camera trajectories around a target (paper Eqs. 7–9), in the OpenCV camera convention."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .se3 import make_transform


@dataclass(frozen=True)
class OrbitConfig:
    """Distribution of orbital trajectories. Angles in degrees where the name says so."""

    distance_range: tuple[float, float] = (1.5, 2.5)
    """Camera distance to the target, sampled uniformly once per trajectory, metres."""
    elevation_deg_range: tuple[float, float] = (20.0, 90.0)
    """Elevation above the target's horizontal plane (90 = straight down), uniform, degrees."""
    yaw_step_std_deg: float = 1.0
    """Std of the per-frame azimuth step Δθ ~ N(0, σ), degrees; one step per trajectory."""
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """World point every camera looks at, metres."""

    def __post_init__(self) -> None:
        lo, hi = self.distance_range
        if not 0 < lo <= hi:
            raise ValueError(f"distance_range must satisfy 0 < lo <= hi, got {self.distance_range}")
        lo, hi = self.elevation_deg_range
        if not -90 <= lo <= hi <= 90:
            raise ValueError(f"elevation_deg_range must lie in [-90, 90] with lo <= hi, got {(lo, hi)}")
        if self.yaw_step_std_deg < 0:
            raise ValueError(f"yaw_step_std_deg must be >= 0, got {self.yaw_step_std_deg}")


def orbit_pose(target: np.ndarray, distance: float, elevation: float, azimuth: float) -> np.ndarray:
    """``T_world_cam (4, 4)`` of a camera on a sphere around ``target`` looking at it (angles in radians).

    The camera's x axis is horizontal (tangent to the orbit) and its y axis points down in the image, so the
    pose stays well defined straight overhead (elevation π/2), unlike a look-at with a fixed up vector.
    """
    ce, se, ca, sa = math.cos(elevation), math.sin(elevation), math.cos(azimuth), math.sin(azimuth)
    outward = np.array([ce * ca, ce * sa, se])
    z = -outward
    x = np.array([-sa, ca, 0.0])
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=-1), np.asarray(target, dtype=float) + distance * outward)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_cam (4, 4)`` of a camera at ``eye`` whose z axis points at ``target``; image-up ≈ ``up``."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("look_at: eye and target coincide")
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)  # z × up points right when y (down) is -up
    if np.linalg.norm(x) < 1e-9:
        raise ValueError(f"look_at: viewing direction {z} is parallel to up {up}; pass another up vector")
    x = x / np.linalg.norm(x)
    return make_transform(np.stack([x, np.cross(z, x), z], axis=-1), eye)


def sample_orbit(n_frames: int, rng: np.random.Generator, cfg: OrbitConfig = OrbitConfig()) -> np.ndarray:
    """Sample one trajectory of ``n_frames`` poses ``T_world_cam (n_frames, 4, 4)``.

    θ_i = θ0 + i·Δθ exactly (the original's linspace made the step N/(N−1) too large).
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    distance = rng.uniform(*cfg.distance_range)
    elevation = math.radians(rng.uniform(*cfg.elevation_deg_range))
    theta0 = rng.uniform(0.0, 2 * math.pi)
    step = math.radians(rng.normal(0.0, cfg.yaw_step_std_deg)) if cfg.yaw_step_std_deg > 0 else 0.0
    target = np.asarray(cfg.target, dtype=float)
    return np.stack([orbit_pose(target, distance, elevation, theta0 + i * step) for i in range(n_frames)])
