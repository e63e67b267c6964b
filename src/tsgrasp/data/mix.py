"""What a data set holds: shares of scene types and of camera trajectories, by named distribution.

``paper`` is the paper's distribution (Eqs. 7–9): objects apart on a flat table, seen along orbits
1.5–2.5 m away. ``robot`` is what a robot's wrist camera sees before a grasp: tables, bins and piles,
approached from 0.8 to 0.3 m with a wider field of view, plus some paper orbits. A drawn type is recorded
per scene (``scene_type``) and per trajectory (``trajectory``) in the shards, so results can be split by it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..geometry import PandaGripper, sample_approach, sample_orbit
from .layouts import BinConfig, PileConfig, bin_layout, pile_layout
from .render import RenderConfig
from .scenes import LibraryObject, Scene, SceneConfig, build_scene, scene_grasps

if TYPE_CHECKING:
    from .generate import GenerateConfig


@dataclass(frozen=True)
class Distribution:
    """Shares of scene types and trajectory kinds (each sums to 1)."""

    scenes: dict[str, float]
    trajectories: dict[str, float]


DISTRIBUTIONS = {
    "paper": Distribution({"table": 1.0}, {"orbit": 1.0}),
    "robot": Distribution({"table": 0.3, "bin": 0.4, "pile": 0.3}, {"orbit": 0.3, "wrist": 0.7}),
}
SCENE_TYPES = ("table", "bin", "pile")
TRAJECTORY_KINDS = ("orbit", "wrist")

def draw(shares: dict[str, float], rng: np.random.Generator) -> str:
    """One key of ``shares`` with its probability (a single key draws nothing, so ``paper`` data sets keep
    the random stream they had before scene types existed)."""
    keys = list(shares)
    if len(keys) == 1:
        return keys[0]
    return keys[int(rng.choice(len(keys), p=np.asarray([shares[k] for k in keys])))]


def compose_scene(kind: str, library: list[LibraryObject], rng: np.random.Generator, scene_cfg: SceneConfig,
                  bin_cfg: BinConfig, pile_cfg: PileConfig, gripper: PandaGripper = PandaGripper()) -> Scene:
    """A scene of type ``kind`` from ``library``: placed (table), dropped into a bin, or piled."""
    if kind == "table":
        return build_scene(library, rng, scene_cfg, gripper)
    if kind not in SCENE_TYPES:
        raise ValueError(f"scene type must be one of {SCENE_TYPES}, got {kind!r}")
    if not library:
        raise ValueError("compose_scene: the object library is empty")
    box, fixture = None, None
    if kind == "bin":
        placed, poses, box = bin_layout(library, rng, bin_cfg, pile_cfg)
        fixture = box.boxes()  # checked exactly (tsgrasp.geometry.boxes): a surface sample let fingers through walls
        rng.integers(2**31)  # the seed that sample drew: still drawn, so that every later draw stays as it was
    else:
        placed, poses = pile_layout(library, rng, pile_cfg)
    grasps, contacts, owner = scene_grasps(placed, list(poses), rng, scene_cfg, gripper, fixture)
    return Scene([o.object_id for o in placed], np.asarray(poses).reshape(-1, 4, 4), grasps, contacts, owner,
                 meshes=[o.mesh for o in placed], scene_type=kind, bin=box)


def view_target(T_world_objs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Where a wrist camera heads: a random object's centre, a few centimetres off (the table centre if empty)."""
    if len(T_world_objs) == 0:
        return np.zeros(3)
    centre = T_world_objs[int(rng.integers(len(T_world_objs))), :3, 3]
    return centre + rng.normal(0.0, 0.03, size=3) * [1, 1, 0.3]


def sample_views(kind: str, scene: Scene, rng: np.random.Generator,
                 cfg: GenerateConfig) -> tuple[np.ndarray, RenderConfig]:
    """Camera poses ``(frames, 4, 4)`` of one trajectory of ``kind`` and the camera that renders it."""
    if kind == "orbit":
        return sample_orbit(cfg.frames, rng, cfg.orbit), cfg.render
    if kind == "wrist":
        poses = sample_approach(cfg.frames, rng, view_target(scene.T_world_objs, rng), cfg.wrist)
        return poses, dataclasses.replace(cfg.render, fov_y_deg=cfg.wrist.fov_y_deg)
    raise ValueError(f"trajectory kind must be one of {TRAJECTORY_KINDS}, got {kind!r}")
