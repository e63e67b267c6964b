"""Choosing grasps to execute: confidence threshold, top-k, the hand check against the observed points, an
optional check against the support plane (a table top: given as a height, or fitted to the frame's points),
farthest-point spread."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from ..data.grasps import gripper_collides
from ..geometry import PandaGripper
from ..geometry.plane import fit_support_plane, heights, plane_from_height
from ..model.point_ops import farthest_point_sample


@dataclass(frozen=True)
class SelectionConfig:
    """Which predicted grasps are returned."""

    threshold: float = 0.5
    """Minimum confidence."""
    top_k: int | None = 5000
    """Keep at most this many of the most confident before spreading them out (None: no cap)."""
    max_grasps: int = 500
    """Farthest-point sample the grasp positions down to this many (the original node's 500)."""
    collision_check: bool = True
    """Drop grasps whose open gripper boxes contain observed points (the hand check). On by default: without
    it 17-20 % of the shipped TSGrasp models' top grasps put the hand into the table in physics, and the check
    costs tens of milliseconds per push (``benchmarks/stream.py`` section 4)."""
    collision_margin: float = 0.0
    """Box inflation for the collision check, metres."""
    extra_opening: float = 0.005
    """Open the gripper this much wider than the predicted width in the collision check, metres."""
    collision_opening: Literal["predicted", "max"] = "max"
    """The opening the collision check poses the fingers at: the predicted width plus ``extra_opening``, or
    fully open (what a hand that opens fully before the approach, like a Panda by default, sweeps)."""
    collision_screen: int = 8
    """Screen a large cloud on every n-th point before testing the survivors on all points
    (``data.grasps.gripper_collides``; exact, 1 turns it off)."""
    fit_support: bool = True
    """Fit the support plane (the table top) to the frame's points (``geometry.plane``: the best-fitting
    near-horizontal plane with almost nothing seen on a parallel surface within reach beyond it) and drop
    grasps whose open hand reaches below it. On by default: the hand check cannot see the table under or
    behind an object, and on the 400 test scenes the fitted plane does what the known table height does (the
    same trial outcome on every frame, no hand in the table; ``benchmarks/stream.py`` section 6 for its
    cost). Where no such plane is seen, nothing is dropped."""
    support_z: float | None = None
    """World-frame height of the surface the objects stand on (a table top), metres, where it is known: used
    instead of the fitted plane (needs the camera pose; ``GraspDetector`` passes it). None: fitted
    (``fit_support``) or unchecked."""
    support_up: Literal["world-z", "any"] = "world-z"
    """Which planes the fit may take for the table: near-horizontal in a z-up world (the camera poses say where up
    is), or any orientation, for points whose pose says nothing about gravity (a lone file, whose world is its
    camera's frame: ``stream.single``)."""

    def __post_init__(self) -> None:
        if not 0 <= self.threshold <= 1:
            raise ValueError(f"threshold must be in [0, 1], got {self.threshold}")
        if self.max_grasps < 1 or (self.top_k is not None and self.top_k < 1):
            raise ValueError("max_grasps and top_k must be >= 1")
        if self.collision_screen < 1:
            raise ValueError(f"collision_screen must be >= 1, got {self.collision_screen}")
        if self.collision_opening not in ("predicted", "max"):
            raise ValueError(f"collision_opening must be 'predicted' or 'max', got {self.collision_opening!r}")
        if self.support_up not in ("world-z", "any"):
            raise ValueError(f"support_up must be 'world-z' or 'any', got {self.support_up!r}")
        z = self.support_z
        if z is not None and not (isinstance(z, int | float) and not isinstance(z, bool) and math.isfinite(z)):
            raise ValueError(f"support_z must be a finite height in metres or None, got {self.support_z!r}")


def select_grasps(positions: torch.Tensor, conf: torch.Tensor, poses: torch.Tensor, widths: torch.Tensor,
                  cloud: torch.Tensor | None, cfg: SelectionConfig, gripper: PandaGripper = PandaGripper(),
                  T_world_cam: np.ndarray | None = None) -> torch.Tensor:
    """Indices of the chosen grasps, most confident first. ``positions (M, 3)``, ``conf (M,)``, ``poses (M, 4, 4)``
    (camera frame); ``T_world_cam (4, 4)`` places them in the world for ``cfg.support_z`` (and tells the
    support fit which way is up)."""
    plane = support_plane(cloud, cfg, T_world_cam) if bool((conf >= cfg.threshold).any()) else None
    return select_on_support(positions, conf, poses, widths, cloud, cfg, plane, gripper)


def select_on_support(positions: torch.Tensor, conf: torch.Tensor, poses: torch.Tensor, widths: torch.Tensor,
                      cloud: torch.Tensor | None, cfg: SelectionConfig, plane: np.ndarray | None,
                      gripper: PandaGripper = PandaGripper()) -> torch.Tensor:
    """``select_grasps`` given the camera-frame support ``plane (4,)`` (``support_plane``; None: no table
    check), for a caller that keeps the plane."""
    idx = torch.nonzero(conf >= cfg.threshold)[:, 0]
    idx = idx[conf[idx].argsort(descending=True)]
    if cfg.top_k is not None:
        idx = idx[: cfg.top_k]
    if plane is not None and len(idx):
        idx = idx[torch.from_numpy(~reaches_below(poses[idx].numpy(), widths[idx].numpy(), plane, cfg, gripper))]
    if cfg.collision_check and cloud is not None and len(idx) and len(cloud):
        points = cloud.numpy()
        if plane is not None:
            # exact: a hand holding a point below the support has a box corner below it (a linear height is
            # lowest at a corner), and those hands were just dropped; this leaves about half the table out
            points = points[heights(points, plane[None])[0] >= 0]
        idx = idx[torch.from_numpy(~collides(poses[idx].numpy(), widths[idx].numpy(), points, cfg, gripper))]
    if len(idx) > cfg.max_grasps:
        picks = farthest_point_sample(positions[idx][None].float(), cfg.max_grasps)[0]
        idx = idx[picks]
        idx = idx[conf[idx].argsort(descending=True)]
    return idx


def support_plane(cloud: torch.Tensor | None, cfg: SelectionConfig,
                  T_world_cam: np.ndarray | None = None) -> np.ndarray | None:
    """The camera-frame support plane ``(4,)`` (``geometry.plane``) the selection checks against: the world
    height ``cfg.support_z`` placed by ``T_world_cam (4, 4)``, the plane fitted to ``cloud (N, 3)`` (among
    near-horizontal ones where ``T_world_cam`` is given), or None."""
    if cfg.support_z is not None:
        if T_world_cam is None:
            raise ValueError("SelectionConfig.support_z is a world-frame height, so select_grasps needs T_world_cam")
        return plane_from_height(T_world_cam, cfg.support_z)
    if cfg.fit_support and cloud is not None and len(cloud):
        # world z is up, as for support_z: only near-horizontal planes where the camera pose is known
        known = T_world_cam is not None and cfg.support_up == "world-z"
        up = np.asarray(T_world_cam, dtype=np.float64)[2, :3] if known else None
        return fit_support_plane(cloud.numpy(), up=up)
    return None


def check_openings(widths: np.ndarray, cfg: SelectionConfig, gripper: PandaGripper) -> np.ndarray:
    """The opening each grasp's hand is checked at: fully open, or the predicted width plus ``extra_opening``
    rounded up to whole millimetres (which only opens wider, and leaves a handful of distinct openings)."""
    if cfg.collision_opening == "max":
        return np.full(len(widths), gripper.max_width)
    return np.minimum(np.ceil((np.asarray(widths, np.float64) + cfg.extra_opening) * 1000) / 1000, gripper.max_width)


def reaches_below(poses: np.ndarray, widths: np.ndarray, plane: np.ndarray, cfg: SelectionConfig,
                  gripper: PandaGripper = PandaGripper()) -> np.ndarray:
    """Whether any corner of each grasp's open hand boxes (``poses (K, 4, 4)`` in the camera frame, inflated by
    ``collision_margin``) lies below the camera-frame ``plane (4,)`` (``geometry.plane``): the simulator's
    table test, exact for boxes against a plane, since a box goes deepest at a corner."""
    plane = np.asarray(plane, dtype=np.float64)
    up = plane[:3] @ np.asarray(poses[:, :3, :3], np.float64)  # (K, 3): height gained along each grasp axis
    h0 = np.asarray(poses[:, :3, 3], np.float64) @ plane[:3] + plane[3]  # (K,) grasp origin's height
    opening = check_openings(widths, cfg, gripper)
    out = np.zeros(len(poses), dtype=bool)
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    for w in np.unique(opening):
        centres, extents = gripper.collision_boxes(float(w))
        corners = (centres[:, None] + signs[None] * (extents[:, None] / 2 + cfg.collision_margin)).reshape(-1, 3)
        group = opening == w
        out[group] = h0[group] + (up[group] @ corners.T).min(axis=1) < 0
    return out


def collides(poses: np.ndarray, widths: np.ndarray, cloud: np.ndarray, cfg: SelectionConfig,
             gripper: PandaGripper = PandaGripper()) -> np.ndarray:
    """Whether each grasp ``poses (K, 4, 4)`` with ``widths (K,)`` has points of ``cloud (N, 3)`` inside its open
    hand. Grasps sharing an opening are checked in one vectorized call (a binned width head predicts a
    handful of widths)."""
    opening = check_openings(widths, cfg, gripper)
    out = np.zeros(len(poses), dtype=bool)
    for w in np.unique(opening):
        group = opening == w
        out[group] = gripper_collides(poses[group], cloud, gripper, cfg.collision_margin, float(w),
                                      screen=cfg.collision_screen)
    return out
