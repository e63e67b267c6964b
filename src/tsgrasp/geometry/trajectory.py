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


@dataclass(frozen=True)
class ApproachConfig:
    """Wrist-camera trajectories: a camera on the arm (or in the hand) closing in on a target, the views a robot
    sees before a grasp, unlike the paper's distant orbits. Angles in degrees where the name says so."""

    start_distance_range: tuple[float, float] = (0.5, 0.8)
    """Camera distance to the target at the first frame, uniform, metres."""
    end_distance_range: tuple[float, float] = (0.3, 0.5)
    """Distance at the last frame, uniform, metres (never farther than the start: the camera approaches)."""
    elevation_deg_range: tuple[float, float] = (35.0, 90.0)
    """Elevation of the viewing direction above the horizontal, uniform, degrees."""
    yaw_step_std_deg: float = 3.0
    """Std of the per-frame azimuth step (the arm also swings sideways), degrees; one step per trajectory."""
    roll_deg_range: tuple[float, float] = (-180.0, 180.0)
    """Camera roll about its optical axis (the wrist's rotation), uniform, degrees, one per trajectory."""
    shake: float = 0.005
    """Std of a per-frame sideways offset of the camera (hand-held shake, arm vibration), metres."""
    pointing_std_deg: float = 1.5
    """Std of a per-frame error in where the camera points, degrees."""
    fov_y_deg: float = 58.0
    """Vertical field of view of the wrist camera (RealSense D4xx depth: 58°), degrees."""

    def __post_init__(self) -> None:
        for name in ("start_distance_range", "end_distance_range", "roll_deg_range"):
            lo, hi = getattr(self, name)
            if lo > hi or (name != "roll_deg_range" and lo <= 0):
                raise ValueError(f"{name} must satisfy 0 < lo <= hi, got {getattr(self, name)}")
        if self.end_distance_range[1] > self.start_distance_range[1]:
            raise ValueError(f"end_distance_range {self.end_distance_range} must not reach beyond "
                             f"start_distance_range {self.start_distance_range}: the camera approaches")
        lo, hi = self.elevation_deg_range
        if not -90 <= lo <= hi <= 90:
            raise ValueError(f"elevation_deg_range must lie in [-90, 90] with lo <= hi, got {(lo, hi)}")
        if min(self.yaw_step_std_deg, self.shake, self.pointing_std_deg) < 0:
            raise ValueError("yaw_step_std_deg, shake and pointing_std_deg must be >= 0")
        if not 5 <= self.fov_y_deg <= 150:
            raise ValueError(f"fov_y_deg must be in [5, 150], got {self.fov_y_deg}")


def small_rotation(rng: np.random.Generator, std_rad: float) -> np.ndarray:
    """A random rotation ``(3, 3)`` by an angle ~ |N(0, std)| about a uniformly random axis (Rodrigues)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.normal(0.0, std_rad)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def sample_approach(n_frames: int, rng: np.random.Generator, target: np.ndarray,
                    cfg: ApproachConfig = ApproachConfig()) -> np.ndarray:
    """One approaching trajectory of ``n_frames`` poses ``T_world_cam (n_frames, 4, 4)`` towards ``target``.

    The distance falls linearly from a start to an end distance, the azimuth steps by a constant Δθ, the
    camera rolls by one angle about its optical axis, and every frame gets a little shake and pointing error.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    start = rng.uniform(*cfg.start_distance_range)
    end = min(rng.uniform(*cfg.end_distance_range), start)
    elevation = math.radians(rng.uniform(*cfg.elevation_deg_range))
    theta0 = rng.uniform(0.0, 2 * math.pi)
    step = math.radians(rng.normal(0.0, cfg.yaw_step_std_deg)) if cfg.yaw_step_std_deg > 0 else 0.0
    roll = math.radians(rng.uniform(*cfg.roll_deg_range))
    c, s = math.cos(roll), math.sin(roll)
    R_roll = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    target = np.asarray(target, dtype=float)
    poses = []
    for i in range(n_frames):
        distance = start + (end - start) * (i / (n_frames - 1) if n_frames > 1 else 1.0)
        T = orbit_pose(target, distance, elevation, theta0 + i * step)
        T[:3, :3] = T[:3, :3] @ R_roll @ small_rotation(rng, math.radians(cfg.pointing_std_deg))
        T[:3, 3] += T[:3, :2] @ rng.normal(0.0, cfg.shake, size=2)  # sideways in the image plane
        poses.append(T)
    return np.stack(poses)
