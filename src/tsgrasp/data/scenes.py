"""Cluttered tabletop scenes in Contact-GraspNet's geometry, with collision-filtered scene grasps.

World frame: the table top is the plane z = 0, centred on the origin; the table box (1.0 × 1.2 × 0.6 m)
lies below it and objects are placed on the 0.6 × 0.6 m support area around the origin.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import shapely
import trimesh
from shapely.geometry import MultiPoint

from ..geometry import PandaGripper, transform_points
from ..geometry.boxes import boxes_hit
from .grasps import ObjectGrasps, gripper_collides
from .poses import compute_stable_poses  # noqa: F401 - re-exported: the library and benchmarks import it here

if TYPE_CHECKING:
    from .layouts import Bin

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SceneConfig:
    """Scene layout and grasp filtering."""

    min_objects: int = 8
    """Fewest objects per scene."""
    max_objects: int = 12
    """Most objects per scene."""
    table_size: tuple[float, float, float] = (1.0, 1.2, 0.6)
    """Table box extents (x, y, z), metres; its top is z = 0."""
    support_size: tuple[float, float] = (0.6, 0.6)
    """Area objects are placed on, metres."""
    table_allowance: float = 0.0
    """Gripper parts may dip this far below the table top, metres. Contact-GraspNet lowers the table by
    0.02 m, but the physics audit (``tsgrasp audit``) found that 30 % of the scene positives kept that way put
    the hand into the table and fail when executed; with 0 the scene positives hold 98 % of the time."""
    placement_tries: int = 100
    """Placement attempts per object before it is dropped."""
    footprint_gap: float = 0.005
    """Minimum gap between object footprints, metres."""
    collision_points: int = 1500
    """Surface samples per object for the gripper–scene collision test."""

    def __post_init__(self) -> None:
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError(f"need 1 <= min_objects <= max_objects, got {self.min_objects}, {self.max_objects}")


@dataclass
class LibraryObject:
    """An object ready to be placed: mesh (own frame), its stable poses and grasps."""

    object_id: str
    mesh: trimesh.Trimesh
    grasps: ObjectGrasps
    stable_poses: np.ndarray  # (S, 4, 4) T_table_obj resting on z = 0
    stable_probs: np.ndarray  # (S,)
    family: str = "mesh"
    """Object family (``families.py``; a user mesh's folder; an ACRONYM category)."""


@dataclass
class Scene:
    """A placed scene: ``K`` objects, ``W`` positive collision-free grasps in the world frame."""

    object_ids: list[str]
    T_world_objs: np.ndarray  # (K, 4, 4)
    grasps: np.ndarray  # (W, 4, 4) T_world_grasp
    contacts: np.ndarray  # (W, 2, 3)
    grasp_object: np.ndarray  # (W,) index into object_ids
    meshes: list[trimesh.Trimesh] = field(default_factory=list, repr=False)
    scene_type: str = "table"
    """``table`` (objects apart at stable poses), ``bin`` (dropped into a bin) or ``pile`` (``layouts.py``)."""
    bin: Bin | None = None
    """The bin of a ``bin`` scene (a fixture: rendered and collision-checked, never grasped)."""

    @property
    def widths(self) -> np.ndarray:
        return np.linalg.norm(self.contacts[:, 1] - self.contacts[:, 0], axis=-1)


def table_mesh(cfg: SceneConfig) -> trimesh.Trimesh:
    sx, sy, sz = cfg.table_size
    return trimesh.creation.box(extents=[sx, sy, sz]).apply_translation([0, 0, -sz / 2])


def yaw_matrix(yaw: float, x: float, y: float) -> np.ndarray:
    T = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    T[:2, 3] = x, y
    return T


def footprint(mesh: trimesh.Trimesh, T: np.ndarray) -> shapely.Polygon:
    return MultiPoint(transform_points(T, mesh.convex_hull.vertices)[:, :2]).convex_hull


def place_objects(objects: list[LibraryObject], rng: np.random.Generator,
                  cfg: SceneConfig) -> tuple[list[LibraryObject], list[np.ndarray]]:
    """Drop objects one by one at random stable poses, yaws and support positions without overlaps."""
    hx, hy = cfg.support_size[0] / 2, cfg.support_size[1] / 2
    placed, poses, prints = [], [], []
    for obj in objects:
        for _ in range(cfg.placement_tries):
            k = rng.choice(len(obj.stable_probs), p=obj.stable_probs)
            T = yaw_matrix(rng.uniform(0, 2 * np.pi), rng.uniform(-hx, hx), rng.uniform(-hy, hy)) @ obj.stable_poses[k]
            fp = footprint(obj.mesh, T)
            if all(fp.distance(other) > cfg.footprint_gap for other in prints):
                placed.append(obj)
                poses.append(T)
                prints.append(fp)
                break
        else:
            log.debug("dropped %s: no free spot after %d tries", obj.object_id, cfg.placement_tries)
    return placed, poses


def hits_table(T_world_grasp: np.ndarray, gripper: PandaGripper, allowance: float) -> np.ndarray:
    """Whether any gripper box corner of each open grasp ``(M, 4, 4)`` dips below ``-allowance``."""
    centres, extents = gripper.collision_boxes(gripper.max_width)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    corners = (centres[:, None] + signs[None] * extents[:, None] / 2).reshape(-1, 3)
    z = transform_points(T_world_grasp, np.broadcast_to(corners, (len(T_world_grasp), *corners.shape)))[..., 2]
    return (z < -allowance).any(axis=-1)


def gripper_hits_boxes(T_world_grasp: np.ndarray, gripper: PandaGripper,
                       boxes: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Whether each fully open gripper ``(M, 4, 4)`` overlaps any of ``boxes`` (``(T_world_box, extents)``)."""
    centres, extents = gripper.collision_boxes(gripper.max_width)
    T_grasp_box = np.tile(np.eye(4), (len(centres), 1, 1))
    T_grasp_box[:, :3, 3] = centres
    return boxes_hit(np.asarray(T_world_grasp)[:, None] @ T_grasp_box, extents, boxes)


def scene_grasps(placed: list[LibraryObject], poses: list[np.ndarray], rng: np.random.Generator,
                 cfg: SceneConfig, gripper: PandaGripper, fixture: list[tuple[np.ndarray, np.ndarray]] | None = None,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positive object grasps moved into the scene, minus those whose gripper hits the table, a neighbour
    (a point sample of its surface) or a fixture made of boxes (``(T_world_box, extents)`` pairs, e.g. a bin's
    floor and walls: tested exactly, :func:`~tsgrasp.geometry.boxes.boxes_hit`)."""
    seeds = rng.integers(2**31, size=len(placed))
    surfaces = [
        transform_points(T, trimesh.sample.sample_surface(o.mesh, cfg.collision_points, seed=int(s))[0])
        for o, T, s in zip(placed, poses, seeds, strict=True)
    ]
    centres = np.array([T[:2, 3] for T in poses])
    radii = np.array([np.linalg.norm(o.mesh.vertices, axis=1).max() for o in placed])
    reach = np.linalg.norm(gripper.palm_size) / 2 + gripper.finger_tip_z
    all_T, all_c, all_i = [np.zeros((0, 4, 4))], [np.zeros((0, 2, 3))], [np.zeros(0, dtype=np.int64)]
    for i, (obj, T) in enumerate(zip(placed, poses, strict=True)):
        pos = obj.grasps.positives
        Tg = T @ pos.transforms
        ok = ~hits_table(Tg, gripper, cfg.table_allowance)
        near = [j for j in range(len(placed)) if j != i and
                np.linalg.norm(centres[j] - centres[i]) < radii[i] + radii[j] + reach]
        others = [surfaces[j] for j in near]
        if others and ok.any():
            ok[ok] &= ~gripper_collides(Tg[ok], np.concatenate(others), gripper, 0.0)
        if fixture and ok.any():
            ok[ok] &= ~gripper_hits_boxes(Tg[ok], gripper, fixture)
        all_T.append(Tg[ok])
        all_c.append(transform_points(T, pos.contacts[ok]))
        all_i.append(np.full(int(ok.sum()), i))
    return np.concatenate(all_T), np.concatenate(all_c), np.concatenate(all_i)


def build_scene(library: list[LibraryObject], rng: np.random.Generator, cfg: SceneConfig = SceneConfig(),
                gripper: PandaGripper = PandaGripper()) -> Scene:
    """Sample a scene from ``library`` (drawn with replacement when it holds fewer objects than needed)."""
    if not library:
        raise ValueError("build_scene: the object library is empty")
    n = int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
    pick = rng.choice(len(library), size=n, replace=len(library) < n)
    placed, poses = place_objects([library[i] for i in pick], rng, cfg)
    grasps, contacts, owner = scene_grasps(placed, poses, rng, cfg, gripper)
    return Scene([o.object_id for o in placed], np.array(poses), grasps, contacts, owner,
                 meshes=[o.mesh for o in placed])


def scene_mesh(scene: Scene, cfg: SceneConfig = SceneConfig(), with_table: bool = True) -> trimesh.Trimesh:
    """All placed objects (and the table and a bin) as one world-frame mesh, for rendering."""
    parts = [m.copy().apply_transform(T) for m, T in zip(scene.meshes, scene.T_world_objs, strict=True)]
    if scene.bin is not None:
        parts.append(scene.bin.mesh())
    if with_table:
        parts.append(table_mesh(cfg))
    return trimesh.util.concatenate(parts)
