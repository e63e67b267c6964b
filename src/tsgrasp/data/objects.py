"""Graspable objects: procedural mesh families, user mesh directories, and a stable object-level split.

Every object has a string id; the train/val/test split is a hash of that id, so an object lands in the
same split on every machine and in every run, and test objects are never trained on.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from .families import FAMILIES, procedural_family

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")


def split_of(object_id: str, fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)) -> str:
    """The split an object id belongs to, from a stable hash (not Python's salted ``hash``)."""
    u = int(hashlib.sha1(object_id.encode()).hexdigest()[:12], 16) / float(16**12)
    edges = np.cumsum(fractions)
    return SPLITS[min(int(np.searchsorted(edges, u, side="right")), 2)]


def object_split(object_id: str, family: str, holdout: tuple[str, ...] = ()) -> str:
    """The split of an object: ``test`` for a held-out family (``--holdout-family``), else by its id hash."""
    return "test" if family in holdout else split_of(object_id)


def family_from_id(object_id: str) -> str:
    """The family an id names by its prefix (``mug_0_00012`` → ``mug``, ACRONYM's ``Mug_<hash>_<scale>`` →
    ``Mug``); ids without one → ``mesh``. For library files written before families were recorded."""
    head, _, _ = object_id.partition("_")
    return head if head and not head.isdigit() and head != object_id else "mesh"


@dataclass(frozen=True)
class ObjectConfig:
    """How procedural objects are made and scaled."""

    min_extent: float = 0.05
    """Smallest allowed longest side, metres."""
    max_extent: float = 0.22
    """Largest allowed longest side, metres."""
    max_grasp_extent: float = 0.075
    """The shortest side must fit in the 0.08 m Panda opening with a margin, metres."""

    def __post_init__(self) -> None:
        if not 0 < self.min_extent < self.max_extent:
            raise ValueError(f"need 0 < min_extent < max_extent, got {self.min_extent}, {self.max_extent}")


def check_mesh(mesh: trimesh.Trimesh, name: str) -> str | None:
    """Why ``mesh`` is unusable, or ``None`` when it is fine."""
    if len(mesh.faces) == 0:
        return "no faces"
    if not np.isfinite(mesh.vertices).all():
        return "NaN or inf vertices"
    if mesh.area <= 0 or not np.isfinite(mesh.area):
        return "zero surface area"
    if np.max(mesh.extents) <= 0:
        return "degenerate extents"
    return None


def fit_to_gripper(mesh: trimesh.Trimesh, cfg: ObjectConfig, name: str = "mesh",
                   level: int = logging.DEBUG) -> trimesh.Trimesh | None:
    """Centre ``mesh`` and scale it so its longest side is within bounds and its shortest fits the gripper.

    Returns ``None`` when no single scale satisfies both. A scale other than 1 is logged at ``level`` with
    its factor, so no object changes size unannounced.
    """
    fit = fit_transform(mesh, cfg, name, level)
    if fit is None:
        return None
    return apply_fit(mesh.copy(), *fit)


def fit_transform(mesh: trimesh.Trimesh, cfg: ObjectConfig, name: str = "mesh",
                  level: int = logging.DEBUG) -> tuple[np.ndarray, float] | None:
    """The centre and scale :func:`fit_to_gripper` applies (``(v - centre) * scale``), or ``None``."""
    centre = mesh.bounds.mean(axis=0)
    ext = np.sort(mesh.extents)
    hi = min(cfg.max_extent / ext[2], cfg.max_grasp_extent / ext[0])
    lo = cfg.min_extent / ext[2]
    if lo > hi:
        return None
    scale = min(max(1.0, lo), hi)
    if scale != 1.0:
        log.log(level, "%s: rescaled by %.4g to fit the gripper (longest side %.4g m -> %.4g m)", name, scale,
                ext[2], ext[2] * scale)
    return centre, scale


def apply_fit(mesh: trimesh.Trimesh, centre: np.ndarray, scale: float) -> trimesh.Trimesh:
    mesh.apply_translation(-centre)
    mesh.apply_scale(scale)
    return mesh


def procedural_id(index: int, seed: int) -> str:
    """The id procedural object number ``index`` of library seed ``seed`` gets (known before it is built)."""
    return f"{procedural_family(index)}_{seed}_{index:05d}"


def make_procedural(object_id: int, seed: int, cfg: ObjectConfig = ObjectConfig()) -> tuple[str, trimesh.Trimesh]:
    """Procedural object number ``object_id``: families cycle, shape parameters come from ``(seed, id)``."""
    family = procedural_family(object_id)
    rng = np.random.default_rng([seed, object_id])
    for _ in range(10):
        mesh = fit_to_gripper(FAMILIES[family](rng), cfg, f"{family} {object_id}")
        if mesh is not None and check_mesh(mesh, family) is None:
            return procedural_id(object_id, seed), mesh
    raise RuntimeError(f"could not make a graspable {family} for id {object_id}")


def random_urdf_dir() -> Path:
    """pybullet_data's ``random_urdfs`` folder (optional extra ``pybullet``)."""
    try:
        import pybullet_data
    except ImportError as err:
        raise ValueError("random_urdfs objects need the optional extra: pip install 'tsgrasp[pybullet]'") from err
    return Path(pybullet_data.getDataPath()) / "random_urdfs"


def make_random_urdf(index: int, cfg: ObjectConfig = ObjectConfig()
                     ) -> tuple[str, trimesh.Trimesh, list[np.ndarray]] | None:
    """Object ``index`` (0–999) of pybullet's random_urdfs: its overlapping boxes boolean-unioned into one
    watertight mesh, scaled to the gripper, and the boxes themselves (``[(V_k, 3)]`` in the object frame):
    they are an exact convex decomposition, which the physics judge would otherwise approximate with CoACD
    at ~30 s an object (empty if a box is not convex after all). ``None`` (with a logged reason) when the
    mesh is unusable."""
    name = f"{index:03d}"
    path = random_urdf_dir() / name / f"{name}.obj"
    mesh = load_mesh(path)
    if mesh is None:
        return None
    pieces = mesh.split(only_watertight=False)
    if len(pieces) > 1:
        try:
            mesh = trimesh.boolean.union(list(pieces))
        except Exception as err:  # noqa: BLE001 - a failed union means "skip this object"
            log.warning("skipping %s: boolean union of %d parts failed (%s)", path, len(pieces), err)
            return None
    reason = check_mesh(mesh, name)
    fit = fit_transform(mesh, cfg, str(path)) if reason is None else None
    if fit is None:
        log.warning("skipping %s: %s", path, reason or "cannot be scaled to fit the gripper")
        return None
    centre, scale = fit
    convex = all(p.is_watertight and p.volume >= 0.99 * p.convex_hull.volume for p in pieces)
    parts = [(np.asarray(p.vertices) - centre) * scale for p in pieces] if convex else []
    return f"urdf_{name}", apply_fit(mesh, centre, scale), parts


MESH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
"""Metres per unit of a user mesh file (``LibraryConfig.mesh_unit``)."""
PLAUSIBLE_SIZE = (0.005, 1.0)
"""Longest side (metres) of an object that can stand on the 0.6 m support area and be seen by the camera."""


def list_mesh_files(root: Path) -> list[tuple[str, Path]]:
    """``(object id, file)`` for every mesh file under ``root``, sorted; the id is the relative path without
    its suffix, ``/`` → ``_``. Two files with one id (``mug.obj`` + ``mug.stl``) raise ``ValueError``."""
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"expected a directory of meshes ({', '.join(MESH_SUFFIXES)}), got {root}")
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    if not files:
        raise ValueError(f"no mesh files ({', '.join(MESH_SUFFIXES)}) under {root}")
    by_id: dict[str, list[Path]] = {}
    for path in files:
        by_id.setdefault(str(path.relative_to(root).with_suffix("")).replace("/", "_"), []).append(path)
    clashes = {k: v for k, v in by_id.items() if len(v) > 1}
    if clashes:
        listed = "; ".join(f"{k}: {', '.join(str(p.relative_to(root)) for p in v)}" for k, v in clashes.items())
        raise ValueError(f"{root}: several mesh files map to one object id ({listed}); rename or remove all but "
                         "one of each, or one object would silently replace the other")
    return [(k, v[0]) for k, v in sorted(by_id.items())]


def size_problem(mesh: trimesh.Trimesh, unit: str) -> str | None:
    """Why a mesh read in ``unit`` cannot be a tabletop object at its true size (naming a unit that fits)."""
    longest = float(np.max(mesh.extents))
    lo, hi = PLAUSIBLE_SIZE
    if lo <= longest <= hi:
        return None
    sizes = {u: longest / MESH_UNITS[unit] * f for u, f in MESH_UNITS.items()}
    # of the units that make it plausible, the one nearest a typical 10 cm object
    fits = sorted((abs(np.log(v / 0.1)), u) for u, v in sizes.items() if lo <= v <= hi)
    hint = f"is the file in {fits[0][1]}? pass --library.mesh-unit {fits[0][1]}" if fits else "check its unit"
    return (f"its longest side is {longest:.4g} m read as {unit}, outside the {lo}-{hi} m of a tabletop object; "
            f"{hint}, or --library.rescale to fit it to the gripper")


def user_mesh(path: Path, unit: str = "m", rescale: bool = False,
              cfg: ObjectConfig = ObjectConfig()) -> trimesh.Trimesh | None:
    """One user mesh in metres, centred on its bounding box: its true size read in ``unit`` (default), or
    fitted to the gripper with ``rescale`` (the factor is logged). ``None``, with a logged reason, when the
    file is broken, implausibly sized, or cannot be fitted."""
    if unit not in MESH_UNITS:
        raise ValueError(f"mesh unit must be one of {sorted(MESH_UNITS)}, got {unit!r}")
    mesh = load_mesh(path, MESH_UNITS[unit])
    if mesh is None:
        return None
    if rescale:
        fitted = fit_to_gripper(mesh, cfg, str(path), logging.INFO)
        if fitted is None:
            log.warning("skipping %s: cannot be scaled to fit the gripper (extents %s m)", path, mesh.extents)
        return fitted
    problem = size_problem(mesh, unit)
    if problem is not None:
        log.warning("skipping %s: %s", path, problem)
        return None
    return mesh.apply_translation(-mesh.bounds.mean(axis=0))


def iter_mesh_dir(root: Path, cfg: ObjectConfig = ObjectConfig(), rescale: bool = False,
                  unit: str = "m") -> Iterator[tuple[str, trimesh.Trimesh]]:
    """Yield ``(id, mesh)`` for every mesh file under ``root`` (see :func:`user_mesh`); broken files are
    skipped with a logged reason."""
    for object_id, path in list_mesh_files(root):
        mesh = user_mesh(path, unit, rescale, cfg)
        if mesh is not None:
            yield object_id, mesh


def load_mesh(path: Path, scale: float = 1.0) -> trimesh.Trimesh | None:
    """Load one mesh file as a single Trimesh (scenes are concatenated); ``None`` with a warning if broken."""
    try:
        loaded = trimesh.load(path, force="mesh", process=True)
    except Exception as err:  # noqa: BLE001 - any parser error means "skip this file"
        log.warning("skipping %s: could not be read (%s)", path, err)
        return None
    reason = check_mesh(loaded, str(path)) if isinstance(loaded, trimesh.Trimesh) else "not a triangle mesh"
    if reason is not None:
        log.warning("skipping %s: %s", path, reason)
        return None
    if scale != 1.0:
        loaded.apply_scale(scale)
    return loaded
