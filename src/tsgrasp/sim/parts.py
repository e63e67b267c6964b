"""Convex parts of library objects for the physics simulator, computed once and cached beside each object.

MuJoCo collides meshes through their convex hulls, so a mug or a bowl simulated as one mesh would have its
cavity filled in: a finger could never enter a handle or a rim. Concave objects are therefore split into
convex parts with CoACD (approximate convex decomposition); objects that are already nearly convex keep
their hull, which is exact for them and costs nothing, and objects built from convex pieces (pybullet's box
unions) keep the pieces stored with them (``object/convex_parts``), exact too. The parts are cached as
``objects/<id>.parts.npz`` (``vertices (V, 3)`` float32, ``offsets (K + 1,)`` int64: part ``k`` is
``vertices[offsets[k]:offsets[k + 1]]``), written atomically, so every trial, audit and evaluation run after
the first reads them back in milliseconds.
"""

from __future__ import annotations

import logging
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..atomic import atomic_path
from ..data.library import load_library_object, pack_parts, read_convex_parts, unpack_parts
from ..data.scenes import LibraryObject
from .world import SimObject

log = logging.getLogger(__name__)

PARTS_SUFFIX = ".parts.npz"


@dataclass(frozen=True)
class DecompositionConfig:
    """When and how finely concave meshes are split into convex parts."""

    convex_ratio: float = 0.95
    """A mesh whose volume is at least this share of its hull's is simulated as its hull (one part)."""
    threshold: float = 0.05
    """CoACD concavity threshold (smaller = finer parts, slower)."""
    max_parts: int = 16
    """Most convex parts per object (MuJoCo's collision cost grows with the number of part pairs)."""
    max_part_vertices: int = 64
    """Vertices kept per part hull (MuJoCo's convex collision is linear in them)."""
    seed: int = 0
    """CoACD's random seed, so the parts are the same on every machine."""

    def __post_init__(self) -> None:
        if not 0 < self.convex_ratio <= 1:
            raise ValueError(f"convex_ratio must be in (0, 1], got {self.convex_ratio}")
        if not 0 < self.threshold < 1:
            raise ValueError(f"threshold must be in (0, 1), got {self.threshold}")
        if self.max_parts < 1 or self.max_part_vertices < 4:
            raise ValueError(f"need max_parts >= 1 and max_part_vertices >= 4, got {self.max_parts}, "
                             f"{self.max_part_vertices}")


def is_nearly_convex(mesh: trimesh.Trimesh, ratio: float) -> bool:
    """Whether the mesh fills at least ``ratio`` of its convex hull (a watertight mesh's volume is exact)."""
    hull_volume = mesh.convex_hull.volume
    if not mesh.is_watertight or hull_volume <= 0:
        return False
    return mesh.volume >= ratio * hull_volume


def reduce_vertices(points: np.ndarray, limit: int) -> np.ndarray:
    """At most ``limit`` hull vertices of ``points``, keeping the hull's extremes (farthest-point order)."""
    hull = trimesh.convex.convex_hull(points).vertices
    if len(hull) <= limit:
        return np.asarray(hull)
    chosen = [int(np.argmax(np.linalg.norm(hull - hull.mean(0), axis=1)))]
    dist = np.linalg.norm(hull - hull[chosen[0]], axis=1)
    for _ in range(limit - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(hull - hull[chosen[-1]], axis=1))
    return np.asarray(hull[chosen])


def decompose(mesh: trimesh.Trimesh, cfg: DecompositionConfig = DecompositionConfig()) -> list[np.ndarray]:
    """Convex parts of ``mesh`` as vertex arrays ``[(V_k, 3)]`` in the mesh frame."""
    if is_nearly_convex(mesh, cfg.convex_ratio):
        return [reduce_vertices(mesh.vertices, cfg.max_part_vertices)]
    parts = run_coacd_isolated(np.asarray(mesh.vertices), np.asarray(mesh.faces), cfg)
    out = [reduce_vertices(v, cfg.max_part_vertices) for v in parts if len(v) >= 4]
    if not out:
        log.warning("CoACD returned no usable part; simulating the convex hull instead")
        return [reduce_vertices(mesh.vertices, cfg.max_part_vertices)]
    return out


COACD_CODE = """
import sys
import coacd
import numpy as np
mesh_file, parts_file, threshold, max_parts, seed = sys.argv[1:]
coacd.set_log_level("error")
with np.load(mesh_file) as f:
    mesh = coacd.Mesh(f["vertices"], f["faces"])
parts = [np.asarray(v) for v, _ in coacd.run_coacd(mesh, threshold=float(threshold),
                                                   max_convex_hull=int(max_parts), seed=int(seed))]
np.savez(parts_file, vertices=np.concatenate(parts) if parts else np.zeros((0, 3)),
         offsets=np.cumsum([0, *[len(v) for v in parts]]))
"""
"""What the child process runs (``python -c``, the layout of :func:`save_parts`): a fresh interpreter that
imports only CoACD and numpy, so nothing of the caller is forked, and no user script without a main guard is
re-run (as a spawn context would)."""


def run_coacd_isolated(vertices: np.ndarray, faces: np.ndarray, cfg: DecompositionConfig,
                       code: str = COACD_CODE) -> list[np.ndarray]:
    """CoACD's part vertices, computed in a child process. CoACD aborts its whole process on some meshes (a
    failed assertion in its triangle intersection test ended an hour-long evaluation on a 53-box union), so
    here a crash loses one decomposition (empty result, logged), not the caller."""
    with tempfile.TemporaryDirectory(prefix="tsgrasp-coacd-") as tmp:
        mesh_file, parts_file = Path(tmp) / "mesh.npz", Path(tmp) / "parts.npz"
        np.savez(mesh_file, vertices=vertices, faces=faces)
        args = [str(mesh_file), str(parts_file), str(cfg.threshold), str(cfg.max_parts), str(cfg.seed)]
        done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
        if done.returncode != 0 or not parts_file.exists():
            log.warning("CoACD crashed on a mesh of %d vertices and %d faces (exit %d): %s", len(vertices),
                        len(faces), done.returncode, done.stderr.strip()[-300:])
            return []
        return load_parts(parts_file)


def parts_path(h5_path: Path) -> Path:
    """Where the parts of the library object stored at ``objects/<id>.h5`` are cached."""
    h5_path = Path(h5_path)
    return h5_path.with_name(h5_path.stem + PARTS_SUFFIX)


def save_parts(path: Path, parts: list[np.ndarray]) -> None:
    vertices, offsets = pack_parts(parts)
    with atomic_path(path) as tmp:
        np.savez(tmp, vertices=vertices, offsets=offsets)


def load_parts(path: Path) -> list[np.ndarray]:
    """Convex parts cached at ``path``; raises ``ValueError`` naming the file if it is not a parts file."""
    try:
        with np.load(path) as f:
            vertices, offsets = f["vertices"], f["offsets"]
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"{path}: expected a parts file with 'vertices' and 'offsets' arrays ({e})") from e
    return unpack_parts(vertices, offsets, str(path))


def object_parts(h5_path: Path, mesh: trimesh.Trimesh,
                 cfg: DecompositionConfig = DecompositionConfig()) -> list[np.ndarray]:
    """The cached parts of a library object, computing and caching them on first use: the exact parts
    stored with the object where it was built from convex pieces (pybullet's box unions), else
    :func:`decompose`."""
    path = parts_path(h5_path)
    if path.exists():
        return load_parts(path)
    stored = read_convex_parts(Path(h5_path)) if Path(h5_path).exists() else None
    if stored:  # exact, so all of them: max_parts only bounds what CoACD may make
        parts = [reduce_vertices(p, cfg.max_part_vertices) for p in stored]
    else:
        parts = decompose(mesh, cfg)
    save_parts(path, parts)
    log.debug("%s: %d convex part(s)", Path(h5_path).stem, len(parts))
    return parts


class SceneObjects:
    """Simulator objects of a data set's scenes, loading each library object (unless given in ``objects``)
    and its convex parts once."""

    def __init__(self, root: Path, parts: DecompositionConfig = DecompositionConfig(),
                 objects: dict[str, LibraryObject] | None = None) -> None:
        self.root, self.parts_cfg = Path(root), parts
        self.objects: dict[str, LibraryObject] = {} if objects is None else objects
        self.parts: dict[str, list[np.ndarray]] = {}

    def library_object(self, object_id: str) -> LibraryObject:
        if object_id not in self.objects:
            self.objects[object_id] = load_library_object(self.root / "objects" / f"{object_id}.h5")
        return self.objects[object_id]

    def __call__(self, object_ids: list[str], T_world_objs: np.ndarray) -> list[SimObject]:
        out = []
        for i, (oid, T) in enumerate(zip(object_ids, T_world_objs, strict=True)):
            if oid not in self.parts:
                h5 = self.root / "objects" / f"{oid}.h5"
                self.parts[oid] = object_parts(h5, self.library_object(oid).mesh, self.parts_cfg)
            out.append(SimObject(f"{oid}#{i}", self.parts[oid], np.asarray(T, dtype=np.float64)))
        return out
