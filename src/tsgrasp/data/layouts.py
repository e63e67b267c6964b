"""Scene types beyond the flat table: objects in a bin, and piles dropped onto each other, settled in MuJoCo.

A *bin* is an open box standing on the table (floor and four walls, a fixture like the table: rendered, seen
by the camera, checked against every grasp, never grasped). Its objects are dropped into it at random
orientations and settled; one that bounces out stays where it lands on the table. A *pile* is the same
drop onto the bare table over a small area, so objects lean on and lie across each other.

Settling runs MuJoCo on each object's convex hull (at most ``hull_vertices`` vertices): splitting mugs and
bowls into convex parts (``sim.parts``) would cost seconds per object per scene, and the hull is what a
dropped object mostly rests on. The rendered mesh and the grasp labels stay the real mesh, so a settled
object may float a few millimetres above a neighbour's cavity but never intersects it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .scenes import LibraryObject

TABLE_SIZE = (1.0, 1.2, 0.6)
"""The table of ``scenes.SceneConfig`` (and ``sim.SimConfig``): top at z = 0."""


@dataclass(frozen=True)
class BinConfig:
    """Bins: open boxes on the table that hold the objects (sizes are inner dimensions, metres)."""

    length_range: tuple[float, float] = (0.28, 0.42)
    """Inner length along the bin's x, uniform."""
    width_range: tuple[float, float] = (0.2, 0.32)
    """Inner width along the bin's y, uniform."""
    height_range: tuple[float, float] = (0.08, 0.16)
    """Wall height above the table, uniform."""
    wall_range: tuple[float, float] = (0.006, 0.012)
    """Wall and floor thickness, uniform."""
    objects_range: tuple[int, int] = (4, 9)
    """Fewest and most objects dropped into a bin."""

    def __post_init__(self) -> None:
        check_ranges(self, ("length_range", "width_range", "height_range", "wall_range"))
        check_counts(self.objects_range)


@dataclass(frozen=True)
class PileConfig:
    """Piles and the MuJoCo settling shared with bins."""

    area: tuple[float, float] = (0.22, 0.22)
    """Area the objects are dropped over, metres (smaller than VGN's 0.3 m workspace: dropped one above the
    other, objects roll apart, and 0.3 m left most of them lying alone)."""
    objects_range: tuple[int, int] = (5, 10)
    """Fewest and most objects per pile."""
    settle_time: float = 2.5
    """Longest simulated settling time, seconds (it stops earlier once everything is still)."""
    still_speed: float = 0.02
    """Settled when no object moves faster than this, m/s (or rad/s)."""
    timestep: float = 0.004
    """Physics step for settling, seconds: resting contact needs no finer step than grasp trials' 2 ms."""
    hull_vertices: int = 48
    """Vertices kept of each object's convex hull in the simulation."""

    def __post_init__(self) -> None:
        if min(self.area) <= 0 or self.settle_time <= 0 or self.timestep <= 0 or self.still_speed <= 0:
            raise ValueError("area, settle_time, timestep and still_speed must be > 0")
        if self.hull_vertices < 4:
            raise ValueError(f"hull_vertices must be >= 4, got {self.hull_vertices}")
        check_counts(self.objects_range)


def check_ranges(cfg: object, names: tuple[str, ...]) -> None:
    for name in names:
        lo, hi = getattr(cfg, name)
        if not 0 < lo <= hi:
            raise ValueError(f"{name} must satisfy 0 < lo <= hi, got {getattr(cfg, name)}")


def check_counts(counts: tuple[int, int]) -> None:
    if not 1 <= counts[0] <= counts[1]:
        raise ValueError(f"objects_range must satisfy 1 <= min <= max, got {counts}")


@dataclass
class Bin:
    """One bin: inner size ``(length, width, height)``, wall thickness, pose on the table (origin: the centre
    of its footprint on the table top, z up)."""

    inner: np.ndarray  # (3,)
    wall: float
    T_world_bin: np.ndarray  # (4, 4)

    def boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Floor and four walls as ``(T_world_box, extents)``."""
        (length, width, height), w = self.inner, self.wall
        outer_l, outer_w = length + 2 * w, width + 2 * w
        local = [((0, 0, w / 2), (outer_l, outer_w, w)),
                 ((+(length + w) / 2, 0, height / 2), (w, outer_w, height)),
                 ((-(length + w) / 2, 0, height / 2), (w, outer_w, height)),
                 ((0, +(width + w) / 2, height / 2), (length, w, height)),
                 ((0, -(width + w) / 2, height / 2), (length, w, height))]
        out = []
        for centre, extents in local:
            T = np.eye(4)
            T[:3, 3] = centre
            out.append((self.T_world_bin @ T, np.asarray(extents, dtype=float)))
        return out

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.util.concatenate([trimesh.creation.box(extents=e, transform=T) for T, e in self.boxes()])

    @property
    def floor_z(self) -> float:
        return float(self.T_world_bin[2, 3] + self.wall)


def sample_bin(rng: np.random.Generator, cfg: BinConfig) -> Bin:
    """A bin of random size near the table centre, at a random yaw."""
    inner = np.array([rng.uniform(*cfg.length_range), rng.uniform(*cfg.width_range), rng.uniform(*cfg.height_range)])
    T = trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi), [0, 0, 1])
    T[:2, 3] = rng.uniform(-0.1, 0.1, size=2)
    return Bin(inner, float(rng.uniform(*cfg.wall_range)), T)


def hull_points(mesh: trimesh.Trimesh, n: int) -> np.ndarray:
    """At most ``n`` vertices of the convex hull, spread by farthest-point selection (deterministic)."""
    v = np.asarray(mesh.convex_hull.vertices)
    if len(v) <= n:
        return v
    chosen = [int(np.argmax(np.linalg.norm(v - v.mean(0), axis=1)))]
    dist = np.linalg.norm(v - v[chosen[0]], axis=1)
    for _ in range(n - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(v - v[chosen[-1]], axis=1))
    return v[chosen]


def drop_poses(objects: list[LibraryObject], rng: np.random.Generator, centre: np.ndarray, area: np.ndarray,
               floor_z: float, T_area: np.ndarray | None = None) -> list[np.ndarray]:
    """Random orientations over a rectangle ``area`` (in the frame ``T_area``), stacked in height so no two
    objects start in contact."""
    poses, z = [], floor_z
    for obj in objects:
        r = float(np.linalg.norm(obj.mesh.vertices, axis=1).max())
        T = np.eye(4)
        T[:3, :3] = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
        xy = rng.uniform(-0.5, 0.5, size=2) * area
        offset = (T_area[:2, :2] @ xy) if T_area is not None else xy
        T[:3, 3] = [centre[0] + offset[0], centre[1] + offset[1], z + r + 0.005]
        z += 2 * r + 0.005
        poses.append(T)
    return poses


def settle_xml(objects: list[LibraryObject], poses: list[np.ndarray], boxes: list[tuple[np.ndarray, np.ndarray]],
               cfg: PileConfig) -> str:
    """MJCF of the table, static fixture boxes and the objects' hulls as free bodies."""
    from ..sim.world import SimConfig, SimObject, object_xml, pose_attrs

    sim = SimConfig(timestep=cfg.timestep)
    assets, bodies = [], []
    for i, (obj, T) in enumerate(zip(objects, poses, strict=True)):
        a, b = object_xml(i, SimObject(obj.object_id, [hull_points(obj.mesh, cfg.hull_vertices)], T), sim)
        assets += a
        bodies.append(b)
    sx, sy, sz = TABLE_SIZE
    fixtures = "".join(f'<geom type="box" {pose_attrs(T)} size="{e[0] / 2} {e[1] / 2} {e[2] / 2}"/>' for T, e in boxes)
    return ('<mujoco model="tsgrasp-settle"><compiler angle="radian"/>'
            f'<option timestep="{cfg.timestep}" integrator="implicitfast"/>'
            f'<default><geom friction="{sim.friction} {sim.torsional_friction} 0.0001" solref="{2 * cfg.timestep} 1"/>'
            f'</default><asset>{"".join(assets)}</asset>'
            f'<worldbody><geom type="box" pos="0 0 {-sz / 2}" size="{sx / 2} {sy / 2} {sz / 2}"/>{fixtures}'
            f'{"".join(bodies)}</worldbody></mujoco>')


def settle(objects: list[LibraryObject], poses: list[np.ndarray], boxes: list[tuple[np.ndarray, np.ndarray]],
           cfg: PileConfig) -> np.ndarray:
    """Drop ``objects`` from ``poses`` among the static ``boxes`` and the table; their resting poses ``(K, 4, 4)``."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(settle_xml(objects, poses, boxes, cfg))
    data = mujoco.MjData(model)
    chunk = max(1, round(0.1 / cfg.timestep))
    for _ in range(max(1, round(cfg.settle_time / (chunk * cfg.timestep)))):
        mujoco.mj_step(model, data, nstep=chunk)
        if np.abs(data.qvel).max(initial=0.0) < cfg.still_speed:
            break
    bodies = np.arange(1, len(objects) + 1)  # body 0 is the world; objects follow in order
    out = np.tile(np.eye(4), (len(objects), 1, 1))
    out[:, :3, :3] = data.xmat[bodies].reshape(-1, 3, 3)
    out[:, :3, 3] = data.xpos[bodies]
    return out


def on_table(poses: np.ndarray) -> np.ndarray:
    """Objects that came to rest on the table top (not off its edge or below it)."""
    hx, hy = TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2
    return (np.abs(poses[:, 0, 3]) < hx) & (np.abs(poses[:, 1, 3]) < hy) & (poses[:, 2, 3] > -0.01)


def pick_objects(library: list[LibraryObject], counts: tuple[int, int], rng: np.random.Generator) -> list:
    n = int(rng.integers(counts[0], counts[1] + 1))
    return [library[i] for i in rng.choice(len(library), size=n, replace=len(library) < n)]


def pile_layout(library: list[LibraryObject], rng: np.random.Generator,
                cfg: PileConfig) -> tuple[list[LibraryObject], np.ndarray]:
    """Objects dropped onto the table over ``cfg.area`` and settled: the ones still on it and their poses."""
    chosen = pick_objects(library, cfg.objects_range, rng)
    centre = rng.uniform(-0.1, 0.1, size=2)
    poses = settle(chosen, drop_poses(chosen, rng, centre, np.asarray(cfg.area), 0.0), [], cfg)
    keep = on_table(poses)
    return [o for o, k in zip(chosen, keep, strict=True) if k], poses[keep]


def bin_layout(library: list[LibraryObject], rng: np.random.Generator, bin_cfg: BinConfig,
               cfg: PileConfig) -> tuple[list[LibraryObject], np.ndarray, Bin]:
    """A bin and objects dropped into it and settled (those that bounce out stay on the table)."""
    box = sample_bin(rng, bin_cfg)
    chosen = pick_objects(library, bin_cfg.objects_range, rng)
    # drop over the inner area minus a margin, so objects start inside the walls
    area = np.maximum(box.inner[:2] - 0.06, 0.02)
    start = drop_poses(chosen, rng, box.T_world_bin[:2, 3], area, box.floor_z, box.T_world_bin)
    poses = settle(chosen, start, box.boxes(), cfg)
    keep = on_table(poses)
    return [o for o, k in zip(chosen, keep, strict=True) if k], poses[keep], box
