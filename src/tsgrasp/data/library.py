"""The object library on disk: one mesh + one ACRONYM-layout grasp file per object.

``DIR/objects/<id>.ply`` holds the mesh (metres, its own frame) and ``DIR/objects/<id>.h5`` its grasps in
the ACRONYM layout, plus ``object/stable_poses`` and ``object/stable_probs`` (our additions). Each file is
written under a temporary name and renamed, so a killed worker never leaves a file that looks complete.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import h5py
import numpy as np
import trimesh

from ..atomic import atomic_path
from ..files import resolve_inside
from .families import procedural_family
from .grasps import GraspSamplerConfig, ObjectGrasps, fill_acronym, read_acronym, sample_object_grasps
from .objects import (
    ObjectConfig,
    family_from_id,
    list_mesh_files,
    load_mesh,
    make_procedural,
    make_random_urdf,
    object_split,
    user_mesh,
)
from .poses import compute_stable_poses
from .scenes import LibraryObject
from .shards import open_h5

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LibraryConfig:
    """Where objects come from and how many."""

    n_objects: int = 100
    """Procedural objects to make (ignored with mesh_dir or acronym_dir)."""
    n_random_urdfs: int = 0
    """Also add this many of pybullet_data's 1 000 random_urdfs (box unions; optional extra `pybullet`)."""
    mesh_dir: Path | None = None
    """A directory of your own meshes (obj/stl/ply/off/glb) to use instead of procedural ones."""
    mesh_unit: Literal["m", "cm", "mm"] = "m"
    """Unit of the mesh_dir files. Meshes keep their true size; one implausible for a tabletop object
    (longest side outside 5 mm - 1 m) is skipped with a warning naming the unit that would fit."""
    rescale: bool = False
    """Scale each mesh_dir mesh into the procedural size range so it fits the gripper (every factor is logged)
    instead of keeping its true size."""
    acronym_dir: Path | None = None
    """A real ACRONYM tree: ``grasps/*.h5`` with mesh paths relative to this directory."""
    seed: int | None = None
    """Seed of the procedural objects and their grasp labels (default: the data set's --seed). Data sets of
    different seeds share one cached library (``cache``) when they give it the same seed."""
    cache: Path | None = None
    """Build the library in, or reuse it from, ``CACHE/library-<key>``, keyed by every library setting and the
    seed, so several data sets share one library; the data set's ``objects`` is then a link to it."""
    objects: ObjectConfig = ObjectConfig()
    grasps: GraspSamplerConfig = GraspSamplerConfig()

    def __post_init__(self) -> None:
        if self.n_objects < 1:
            raise ValueError(f"n_objects must be >= 1, got {self.n_objects}")
        if not 0 <= self.n_random_urdfs <= 1000:
            raise ValueError(f"n_random_urdfs must be in [0, 1000], got {self.n_random_urdfs}")
        if self.mesh_dir is not None and self.acronym_dir is not None:
            raise ValueError("give mesh_dir or acronym_dir, not both")


def save_object(out_dir: Path, object_id: str, mesh: trimesh.Trimesh, grasps: ObjectGrasps, family: str,
                stable: tuple[np.ndarray, np.ndarray] | None = None,
                convex_parts: list[np.ndarray] | None = None) -> Path:
    """Write mesh + grasp file (with ``object/family`` and the ``stable`` poses, computed when not given) for
    one object atomically; returns the h5 path. ``convex_parts`` (``[(V_k, 3)]``, an exact convex
    decomposition where the object is built from convex pieces) is stored for the physics judge."""
    mesh_path = out_dir / f"{object_id}.ply"
    with atomic_path(mesh_path) as tmp:
        mesh.export(tmp, file_type="ply")
    poses, probs = compute_stable_poses(mesh) if stable is None else stable
    h5_path = out_dir / f"{object_id}.h5"
    with atomic_path(h5_path) as tmp, h5py.File(tmp, "w") as f:
        fill_acronym(f, grasps, mesh_path.name)
        f["object/stable_poses"] = poses
        f["object/stable_probs"] = probs
        f["object/family"] = family
        if convex_parts:
            write_convex_parts(f, convex_parts)
    return h5_path


def pack_parts(parts: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Convex parts ``[(V_k, 3)]`` as ``vertices (V, 3)`` float32 and ``offsets (K + 1,)`` int64: part ``k`` is
    ``vertices[offsets[k]:offsets[k + 1]]`` (the layout of ``object/convex_parts`` and the judge's cache)."""
    offsets = np.cumsum([0, *[len(p) for p in parts]]).astype(np.int64)
    return np.concatenate(parts).astype(np.float32), offsets


def unpack_parts(vertices: np.ndarray, offsets: np.ndarray, source: str) -> list[np.ndarray]:
    """The parts of :func:`pack_parts` back (float64); ``ValueError`` naming ``source`` if inconsistent."""
    if vertices.ndim != 2 or vertices.shape[1] != 3 or offsets[0] != 0 or offsets[-1] != len(vertices):
        raise ValueError(f"{source}: inconsistent convex parts (vertices {vertices.shape}, "
                         f"offsets {offsets[[0, -1]]})")
    return [vertices[a:b].astype(np.float64) for a, b in zip(offsets[:-1], offsets[1:], strict=True)]


def write_convex_parts(f: h5py.File, parts: list[np.ndarray]) -> None:
    """``object/convex_parts/vertices`` and ``offsets`` (:func:`pack_parts`) of an open library file."""
    f["object/convex_parts/vertices"], f["object/convex_parts/offsets"] = pack_parts(parts)


def read_convex_parts(h5_path: Path) -> list[np.ndarray] | None:
    """The convex parts stored with a library object, or ``None`` where it has none (most objects)."""
    with h5py.File(h5_path, "r") as f:
        if "object/convex_parts" not in f:
            return None
        vertices = np.asarray(f["object/convex_parts/vertices"])
        offsets = np.asarray(f["object/convex_parts/offsets"])
    return unpack_parts(vertices, offsets, f"{h5_path}: object/convex_parts")


def make_library_object(index: int, cfg: LibraryConfig, seed: int, out_dir: Path) -> str | None:
    """Create object ``index`` (or skip it if already on disk); returns its id.

    Indices below ``n_objects`` are procedural; the next ``n_random_urdfs`` are pybullet's random_urdfs.
    """
    if index >= cfg.n_objects:
        made = make_random_urdf(index - cfg.n_objects, cfg.objects)
        if made is None:
            return None
        (object_id, mesh, convex_parts), family = made, "urdf"
    else:
        (object_id, mesh), family = make_procedural(index, seed, cfg.objects), procedural_family(index)
        convex_parts = []
    if (out_dir / f"{object_id}.h5").exists():
        return object_id
    grasps = sample_object_grasps(mesh, np.random.default_rng([seed, 7, index]), cfg.grasps)
    if not grasps.positives.success.any():
        log.warning("object %s has no successful grasp; kept as clutter only", object_id)
    save_object(out_dir, object_id, mesh, grasps, family, convex_parts=convex_parts)
    return object_id


def user_mesh_tasks(cfg: LibraryConfig, seed: int, out_dir: Path) -> list[tuple]:
    """One task per mesh file of ``cfg.mesh_dir`` for :func:`import_user_mesh` (ids checked for clashes)."""
    return [(i, object_id, str(path), cfg, seed, str(out_dir), user_family(cfg.mesh_dir, path))
            for i, (object_id, path) in enumerate(list_mesh_files(cfg.mesh_dir))]


def user_family(root: Path, path: Path) -> str:
    """A user mesh's family: its top-level folder under ``root`` (``mugs/a.obj`` → ``mugs``), else ``mesh``."""
    parts = Path(path).relative_to(root).parts
    return parts[0] if len(parts) > 1 else "mesh"


def import_user_mesh(task: tuple) -> tuple[str | None, list[tuple[int, str]]]:
    """Load, size and label one user mesh and store it (skipped if already stored); runs in a worker.

    Returns the object id (None if the mesh was skipped) and the log lines it produced, each naming the
    mesh file, for the parent process to log: spawned workers have no log handlers of their own.
    """
    i, object_id, path, cfg, seed, out_dir, family = task
    out_dir = Path(out_dir)
    with collect_logs(path) as lines:
        if (out_dir / f"{object_id}.h5").exists():
            return object_id, lines
        mesh = user_mesh(Path(path), cfg.mesh_unit, cfg.rescale, cfg.objects)
        if mesh is None:
            return None, lines
        grasps = sample_object_grasps(mesh, np.random.default_rng([seed, 7, i]), cfg.grasps)
        if not grasps.positives.success.any():
            log.warning("object %s has no successful grasp; kept as clutter only", object_id)
        save_object(out_dir, object_id, mesh, grasps, family)
    return object_id, lines


@contextmanager
def collect_logs(source: str) -> Iterator[list[tuple[int, str]]]:
    """Collect the INFO+ records of the tsgrasp and trimesh loggers and the Python warnings raised inside the
    block as ``(level, "source: message")`` lines (filled in when the block ends), instead of emitting them."""
    lines: list[tuple[int, str]] = []

    class Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append((record.levelno, f"{source}: {record.getMessage()}"))

    handler = Collect(logging.INFO)
    loggers = [logging.getLogger("tsgrasp"), logging.getLogger("trimesh")]
    saved = [(lg.level, lg.propagate) for lg in loggers]
    for lg in loggers:
        lg.addHandler(handler)
        lg.setLevel(logging.INFO)
        lg.propagate = False
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield lines
    finally:
        for lg, (level, propagate) in zip(loggers, saved, strict=True):
            lg.removeHandler(handler)
            lg.setLevel(level)
            lg.propagate = propagate
        lines.extend((logging.WARNING, f"{source}: {w.category.__name__}: {w.message}") for w in caught)


def import_acronym(cfg: LibraryConfig, out_dir: Path) -> Iterator[str | None]:
    """Copy real ACRONYM objects (grasps + scaled ShapeNet mesh) into the library, yielding each grasp file's
    object id. A file that cannot be read, or whose mesh cannot, is skipped with a warning naming it (a partial
    ShapeNetSem download is the common case) and yields None; none readable at all is an error."""
    files = sorted((Path(cfg.acronym_dir) / "grasps").glob("*.h5"))
    if not files:
        raise ValueError(f"expected ACRONYM grasp files under {cfg.acronym_dir}/grasps/*.h5, found none")
    imported = 0
    for path in files:
        object_id = path.stem
        if not (out_dir / f"{object_id}.h5").exists():
            try:
                acronym_object = read_acronym_object(cfg, path)
            except ValueError as err:
                log.warning("skipping %s", err)
                acronym_object = None
            if acronym_object is None:
                yield None
                continue
            mesh, grasps = acronym_object
            save_object(out_dir, object_id, mesh, grasps, family_from_id(object_id))  # ACRONYM: Category_hash_scale
        imported += 1
        yield object_id
    if not imported:
        raise ValueError(f"none of the {len(files)} ACRONYM grasp files under {cfg.acronym_dir}/grasps could be "
                         "imported (each is named in a warning above)")


def read_acronym_object(cfg: LibraryConfig, path: Path) -> tuple[trimesh.Trimesh, ObjectGrasps] | None:
    """The scaled mesh and grasps of one ACRONYM file; None (with load_mesh's warning) for an unreadable mesh."""
    with open_h5(path, "an ACRONYM grasp file", remedy="") as f:
        if "object/file" not in f or "object/scale" not in f:
            raise ValueError(f"{path}: expected an ACRONYM grasp file with object/file and object/scale")
        mesh_file = f["object/file"][()]
        scale = float(f["object/scale"][()])
    mesh_file = mesh_file.decode() if isinstance(mesh_file, bytes) else str(mesh_file)
    mesh = load_mesh(resolve_inside(cfg.acronym_dir, mesh_file, f"{path}: object/file"), scale)
    if mesh is None:
        return None
    # ACRONYM grasps are in the mesh's own frame; re-centring would move them, so keep the frame as is
    grasps, _, _ = read_acronym(path, mesh)
    return mesh, grasps


def load_library_object(h5_path: Path) -> LibraryObject:
    """Read one object (mesh, grasps, stable poses, family) back from the library; errors name the file."""
    open_h5(h5_path, "a library object file").close()  # a clear error for a file h5py cannot open
    try:
        grasps, mesh_file, _ = read_acronym(h5_path)
        with h5py.File(h5_path, "r") as f:
            poses = np.asarray(f["object/stable_poses"])
            probs = np.asarray(f["object/stable_probs"])
            family = read_family(f, h5_path.stem)
    except (KeyError, OSError) as err:
        raise ValueError(f"{h5_path}: expected a library object file (ACRONYM grasps plus object/stable_poses "
                         f"and object/stable_probs), reading it failed ({err})") from err
    mesh_path = resolve_inside(h5_path.parent, mesh_file, f"{h5_path}: object/file")
    try:
        mesh = trimesh.load(mesh_path, force="mesh", process=False)
    except Exception as err:  # noqa: BLE001 - trimesh raises many types for a bad file; all mean "unreadable"
        raise ValueError(f"{mesh_path}: expected the PLY mesh of {h5_path.name}, could not read it ({err})") from err
    return LibraryObject(h5_path.stem, mesh, grasps, poses, probs, family)


def read_family(f: h5py.File, object_id: str) -> str:
    """``object/family`` of an open library file; files written before it was recorded name it by id prefix."""
    if "object/family" not in f:
        return family_from_id(object_id)
    value = f["object/family"][()]
    return value.decode() if isinstance(value, bytes) else str(value)


def library_families(out_dir: Path) -> dict[str, str]:
    """Object id → family of every object under ``out_dir``, sorted by id (reads only the family records)."""
    families = {}
    for path in sorted(Path(out_dir).glob("*.h5")):
        with open_h5(path, "a library object file") as f:
            families[path.stem] = read_family(f, path.stem)
    return families


def dataset_holdout(out_dir: Path) -> tuple[str, ...]:
    """The held-out families recorded in the ``meta.json`` of the data set whose ``objects`` is ``out_dir``."""
    from ..files import read_json_object

    meta = Path(out_dir).parent / "meta.json"
    if not meta.exists():
        return ()
    config = read_json_object(meta, "the data set record (config, seed, tsgrasp version)", ("config",))["config"]
    return tuple(config.get("holdout_family", ()))


def load_library(out_dir: Path, split: str | None = None,
                 holdout: tuple[str, ...] | None = None) -> list[LibraryObject]:
    """All library objects under ``out_dir`` (optionally one split), sorted by id for determinism.

    Objects of a ``holdout`` family are test objects; by default the held-out families are those of the data
    set ``out_dir`` belongs to (its ``meta.json``), so every reader splits a data set's objects alike.
    """
    holdout = dataset_holdout(out_dir) if holdout is None else holdout
    families = library_families(out_dir)
    return [load_library_object(Path(out_dir) / f"{oid}.h5") for oid, family in families.items()
            if split is None or object_split(oid, family, holdout) == split]
