"""Per-object grasp labels: antipodal sampling, gripper collision, contact points, ACRONYM h5 files.

A candidate grasp is built from a surface point ``p`` with inward normal: the baseline ``b = -n`` is cast
through the object to the opposite surface, the gripper is centred on the two surface points with a random
approach ``a ⟂ b``, fully open (0.08 m, as in ACRONYM). Contacts are then computed exactly as
Contact-GraspNet defines them: two rays from the open finger pads toward each other, first hits, valid if
within 0.08 m of their origin. A grasp is *successful* when both contacts exist, they are antipodal
within the friction cone (μ), the contact width fits the gripper and the open gripper does not collide
with the object. Failed candidates are kept as negatives, as ACRONYM does.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import trimesh

from ..atomic import atomic_path
from ..geometry import PANDA_MAX_WIDTH, PandaGripper, transform_points
from ..geometry.boxes import in_box
from ..geometry.grasp import grasp_rotation

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GraspSamplerConfig:
    """Antipodal grasp sampling per object."""

    n_candidates: int = 2000
    """Candidate grasps sampled per object (ACRONYM has ~2000)."""
    friction: float = 0.4
    """Friction coefficient μ; both contact normals must lie in the cone of half-angle atan(μ)."""
    collision_points: int = 4000
    """Surface samples of the object used to test gripper collision."""
    collision_margin: float = 0.001
    """Inflation of the gripper boxes in the collision test, metres."""

    def __post_init__(self) -> None:
        if self.n_candidates < 1:
            raise ValueError(f"n_candidates must be >= 1, got {self.n_candidates}")
        if not 0 < self.friction <= 2:
            raise ValueError(f"friction must be in (0, 2], got {self.friction}")


@dataclass
class ObjectGrasps:
    """Grasps of one object in its mesh frame. ``M`` grasps."""

    transforms: np.ndarray  # (M, 4, 4) T_obj_grasp, gripper open at 0.08 m
    success: np.ndarray  # (M,) bool
    contacts: np.ndarray  # (M, 2, 3) finger contacts, NaN where a ray missed

    def __post_init__(self) -> None:
        m = len(self.transforms)
        if self.transforms.shape != (m, 4, 4) or self.success.shape != (m,) or self.contacts.shape != (m, 2, 3):
            raise ValueError(
                f"ObjectGrasps: expected transforms (M,4,4), success (M,), contacts (M,2,3); got "
                f"{self.transforms.shape}, {self.success.shape}, {self.contacts.shape}"
            )

    @property
    def positives(self) -> ObjectGrasps:
        ok = self.success & np.isfinite(self.contacts).all(axis=(1, 2))
        return ObjectGrasps(self.transforms[ok], self.success[ok], self.contacts[ok])

    @property
    def widths(self) -> np.ndarray:
        """Contact width per grasp ``(M,)``: distance between its two contacts."""
        return np.linalg.norm(self.contacts[:, 1] - self.contacts[:, 0], axis=-1)


def random_perpendicular(b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors ``(M, 3)`` perpendicular to unit ``b (M, 3)``, uniform in angle around it."""
    helper = np.where(np.abs(b[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(b, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(b, u)
    phi = rng.uniform(0, 2 * np.pi, size=(len(b), 1))
    return np.cos(phi) * u + np.sin(phi) * v


def cast_first_hits(mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray: points ``(M, 3)`` (NaN on a miss) and face normals ``(M, 3)``."""
    hits = np.full_like(origins, np.nan)
    normals = np.full_like(origins, np.nan)
    if len(origins) == 0:
        return hits, normals
    locs, ray_idx, tri_idx = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    hits[ray_idx] = locs
    normals[ray_idx] = mesh.face_normals[tri_idx]
    return hits, normals


def finger_contacts(mesh: trimesh.Trimesh, T_obj_grasp: np.ndarray,
                    gripper: PandaGripper) -> tuple[np.ndarray, np.ndarray]:
    """Contact-GraspNet contacts of open grasps ``(M, 4, 4)``: points ``(M, 2, 3)`` and normals, NaN if invalid.

    Rays start at the open pads (±w_max/2) and point at each other; a hit counts within w_max of its origin,
    and a grasp keeps contacts only if both rays hit.
    """
    pads = transform_points(T_obj_grasp, gripper.finger_pads(gripper.max_width)[None].repeat(len(T_obj_grasp), 0))
    b = T_obj_grasp[:, :3, 0]
    origins = np.concatenate([pads[:, 0], pads[:, 1]])
    dirs = np.concatenate([b, -b])
    hits, normals = cast_first_hits(mesh, origins, dirs)
    dist = np.linalg.norm(hits - origins, axis=1)
    bad = ~(dist <= gripper.max_width)
    hits[bad], normals[bad] = np.nan, np.nan
    m = len(T_obj_grasp)
    contacts = np.stack([hits[:m], hits[m:]], axis=1)
    normals = np.stack([normals[:m], normals[m:]], axis=1)
    missing = ~np.isfinite(contacts).all(axis=(1, 2))
    contacts[missing], normals[missing] = np.nan, np.nan
    return contacts, normals


def sample_candidates(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator, gripper: PandaGripper) -> np.ndarray:
    """Open-gripper candidate poses ``T_obj_grasp (n, 4, 4)`` centred on antipodal-ish surface pairs."""
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(2**31)))
    b = -mesh.face_normals[face]
    far, _ = cast_first_hits(mesh, pts + 1e-4 * b, b)
    mid = np.where(np.isfinite(far), (pts + far) / 2, pts + b * gripper.max_width / 4)
    a = random_perpendicular(b, rng)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = grasp_rotation(b, a)
    T[:, :3, 3] = mid - gripper.depth * a
    return T


def is_antipodal(contacts: np.ndarray, normals: np.ndarray, baseline: np.ndarray, friction: float) -> np.ndarray:
    """Both outward normals oppose the closing directions within the friction cone: ``(M,)`` bool."""
    cos_cone = math.cos(math.atan(friction))
    # finger 0 closes along +b, so its contact's outward normal must point along -b; finger 1 the reverse
    c0 = -(normals[:, 0] * baseline).sum(-1)
    c1 = (normals[:, 1] * baseline).sum(-1)
    finite = np.isfinite(contacts).all(axis=(1, 2))
    return finite & (np.nan_to_num(c0) >= cos_cone) & (np.nan_to_num(c1) >= cos_cone)


def gripper_collides(T_frame_grasp: np.ndarray, points: np.ndarray, gripper: PandaGripper, margin: float,
                     width: float | None = None, chunk: int = 128, screen: int = 8) -> np.ndarray:
    """Whether each grasp ``(M, 4, 4)`` has any of ``points (P, 3)`` (same frame) inside its gripper boxes.

    The test is the hot loop of data generation and of the selection's hand check. All gripper-frame
    coordinates of a chunk of grasps come from one float32 product of the homogeneous points ``(P, 4)`` with
    a ``(4, 3·m)`` matrix of the grasps' inverse rotations and offsets, giving contiguous ``(P, m)`` rows per
    axis, and an interval shared by several boxes (the fingers' y and z ranges) is compared once: 3x faster
    than comparing ``(m, P, 3)`` triples box by box. Points outside the box around every grasp's bounding
    sphere in a chunk are dropped first, and grasps are chunked in spatial order (sorted by a coarse cell of
    their sphere centre), so a chunk covers a small part of a scene: exact, since only points that cannot
    touch any grasp of the chunk are dropped.

    Clouds of over ``screen`` x 256 points are screened first: every ``screen``-th point is tested, and only
    the grasps that none of those hit are tested against all points. Exact too (a hit on a subset is a hit),
    and several times faster where most grasps collide, as a table or a neighbour fills hundreds of
    points into a hand that is inside it; ``screen=1`` turns it off.
    """
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if screen > 1 and len(pts) > 256 * screen:
        out = gripper_collides(T_frame_grasp, pts[::screen], gripper, margin, width, chunk, screen=1)
        # the survivors are scattered, so smaller chunks keep each chunk's crop of the full cloud small
        out[~out] = gripper_collides(np.asarray(T_frame_grasp).reshape(-1, 4, 4)[~out], pts, gripper, margin,
                                     width, max(chunk // 4, 1), screen=1)
        return out
    centres, extents = gripper.collision_boxes(gripper.max_width if width is None else width)
    lo, hi = centres - extents / 2 - margin, centres + extents / 2 + margin
    mid_local = (lo.min(0) + hi.max(0)) / 2  # every box lies within `radius` of this gripper-frame point
    radius = float(np.linalg.norm((hi.max(0) - lo.min(0)) / 2))
    T = np.asarray(T_frame_grasp, dtype=np.float32).reshape(-1, 4, 4)
    out = np.zeros(len(T), dtype=bool)
    mids = T[:, :3, 3] + T[:, :3, :3] @ mid_local.astype(np.float32)
    cells = np.floor(mids / radius).astype(np.int64)
    order = np.lexsort(cells.T[::-1])
    for start in range(0, len(T), chunk):
        ids = order[start : start + chunk]
        R, t, c = T[ids, :3, :3], T[ids, :3, 3], mids[ids]
        keep = in_box(pts, np.concatenate([c.min(0) - radius, c.max(0) + radius]))  # float32, as pts
        if not keep.any():
            continue
        p = np.concatenate([pts[keep], np.ones((int(keep.sum()), 1), np.float32)], axis=1)
        # gripper-frame coordinate k of point p under grasp j: (p - t_j) · R_j[:, k]
        W = np.concatenate([R.transpose(2, 1, 0), -np.einsum("mi,mik->km", t, R)[:, None]], axis=1)  # (3, 4, m)
        coords = (p @ W.transpose(1, 0, 2).reshape(4, -1)).reshape(len(p), 3, -1)
        out[ids] = inside_boxes(coords, lo, hi).any(axis=0)
    return out


def inside_boxes(coords: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``(P, m)``: whether point ``p`` is inside any box ``[lo_b, hi_b]`` under grasp ``j``, from gripper-frame
    coordinates ``coords (P, 3, m)``; each distinct (axis, interval) is compared once."""
    intervals: dict[tuple[int, float, float], np.ndarray] = {}
    inside = np.zeros((coords.shape[0], coords.shape[2]), dtype=bool)
    for b in range(len(lo)):
        box = None
        for k in range(3):
            key = (k, float(lo[b, k]), float(hi[b, k]))
            if key not in intervals:
                intervals[key] = (coords[:, k] >= key[1]) & (coords[:, k] <= key[2])
            box = intervals[key] if box is None else box & intervals[key]
        inside |= box
    return inside


def sample_object_grasps(mesh: trimesh.Trimesh, rng: np.random.Generator,
                         cfg: GraspSamplerConfig = GraspSamplerConfig(),
                         gripper: PandaGripper = PandaGripper()) -> ObjectGrasps:
    """Label ``cfg.n_candidates`` grasps of ``mesh`` (mesh frame), successes and failures alike."""
    T = sample_candidates(mesh, cfg.n_candidates, rng, gripper)
    contacts, normals = finger_contacts(mesh, T, gripper)
    surface, _ = trimesh.sample.sample_surface_even(mesh, cfg.collision_points, seed=int(rng.integers(2**31)))
    ok = is_antipodal(contacts, normals, T[:, :3, 0], cfg.friction)
    width = np.linalg.norm(contacts[:, 1] - contacts[:, 0], axis=-1)
    ok &= np.nan_to_num(width, nan=np.inf) <= PANDA_MAX_WIDTH
    ok[ok] &= ~gripper_collides(T[ok], surface, gripper, cfg.collision_margin)
    return ObjectGrasps(T, ok, contacts)


# -- ACRONYM h5 files -------------------------------------------------------------------------------


def write_acronym(path: Path, grasps: ObjectGrasps, mesh_file: str, scale: float = 1.0) -> None:
    """Write grasps in the ACRONYM layout (+ ``grasps/contact_points``), atomically (temp name, rename)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        fill_acronym(f, grasps, mesh_file, scale)


def fill_acronym(f: h5py.File, grasps: ObjectGrasps, mesh_file: str, scale: float = 1.0) -> None:
    """Write the ACRONYM datasets into an open file (``write_acronym`` wraps this atomically)."""
    f["object/file"] = mesh_file
    f["object/scale"] = float(scale)
    f["grasps/transforms"] = grasps.transforms.astype(np.float64)
    f["grasps/qualities/flex/object_in_gripper"] = grasps.success.astype(np.int64)
    f["grasps/contact_points"] = grasps.contacts.astype(np.float32)


def read_acronym(path: Path, mesh: trimesh.Trimesh | None = None,
                 gripper: PandaGripper = PandaGripper()) -> tuple[ObjectGrasps, str, float]:
    """Read an ACRONYM grasp file (ours or the real data set) → grasps, mesh file, scale.

    Real ACRONYM files have no contact points: pass the (scaled) ``mesh`` and they are computed with the
    Contact-GraspNet ray rule. Without a mesh such a file raises ``ValueError``.
    """
    with h5py.File(path, "r") as f:
        for key in ("grasps/transforms", "grasps/qualities/flex/object_in_gripper", "object/file"):
            if key not in f:
                raise ValueError(f"{path}: not an ACRONYM grasp file, missing dataset '{key}'")
        T = np.asarray(f["grasps/transforms"], dtype=np.float64)
        success = np.asarray(f["grasps/qualities/flex/object_in_gripper"]).astype(bool)
        mesh_file = f["object/file"][()]
        mesh_file = mesh_file.decode() if isinstance(mesh_file, bytes) else str(mesh_file)
        scale = float(f["object/scale"][()]) if "object/scale" in f else 1.0
        contacts = np.asarray(f["grasps/contact_points"], dtype=np.float64) if "grasps/contact_points" in f else None
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"{path}: grasps/transforms expected shape (M, 4, 4), got {T.shape}")
    if contacts is None:
        if mesh is None:
            raise ValueError(f"{path} has no grasps/contact_points; pass its mesh to compute them")
        contacts, _ = finger_contacts(mesh, T, gripper)
    return ObjectGrasps(T, success, contacts), mesh_file, scale
