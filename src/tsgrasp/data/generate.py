"""``tsgrasp generate``: object library, then scene shards of depth videos, in parallel and resumable.

Layout of ``DIR``::

    meta.json                 config, seeds, code version (written first; a re-run must match it)
    objects/<id>.ply|.h5      the object library (see ``library.py``)
    shards/shard-00000.h5     ``scenes_per_shard`` scenes each (see ``shards.py``)

Scene ``i`` draws everything from ``default_rng([seed, 1, i])``, so any shard can be (re)made alone by any
worker and the result is identical; a re-run skips shards that are complete and makes the rest (including a
short last shard of a run with fewer ``--scenes``: a larger count extends the set, a smaller one is refused).
The directory may be reached by another path or moved between runs. Temporary files of killed writers are
removed when a run starts.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing as mp
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from ..atomic import clean_stale_temps
from ..geometry import ApproachConfig, OrbitConfig
from .cache import library_dir, library_record, link_objects
from .families import procedural_family
from .layouts import BinConfig, PileConfig
from .library import (
    LibraryConfig,
    collect_logs,
    import_acronym,
    import_user_mesh,
    library_families,
    load_library,
    make_library_object,
    user_mesh_tasks,
)
from .mix import DISTRIBUTIONS, compose_scene, draw, sample_views
from .objects import SPLITS, object_split, procedural_id, split_of
from .render import RayScene, RenderConfig, render_trajectory
from .resume import check_foreign_files, check_format, check_meta, shard_done, shard_path, shard_scenes
from .scenes import SceneConfig, scene_mesh
from .shards import SceneRecord, TrajectoryRecord, write_shard

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GenerateConfig:
    """Generate a synthetic ACRONYM-style grasp data set of rendered depth videos."""

    out: Path = Path("data/synthetic")
    """Output directory (created; re-running on it resumes)."""
    scenes: int = 100
    """Number of scenes."""
    frames: int = 4
    """Frames per trajectory."""
    trajectories_per_scene: int = 2
    """Independent camera orbits rendered per scene (each is one training example)."""
    workers: int = 1
    """Worker processes (with --backend ray and no --ray-address: CPUs of the local Ray instance)."""
    backend: Literal["local", "ray"] = "local"
    """Where the shard tasks run: local worker processes, or Ray tasks (optional extra ``ray``)."""
    ray_address: str | None = None
    """Ray cluster to run on (``auto``, ``HOST:PORT``, ``ray://HOST:10001``); none starts a local instance."""
    seed: int = 0
    """Seed of everything: objects, scenes, trajectories, noise."""
    scenes_per_shard: int = 10
    """Scenes per shard file (the unit of resumption)."""
    preview: bool = False
    """Write preview.png (a scene, its grasps and depth frames) after generating."""
    object_split: bool = True
    """Scenes use only objects of their own split (False: every object, e.g. to evaluate on your meshes)."""
    holdout_family: tuple[str, ...] = ()
    """Object families held out of training: all their objects are test objects (a generalisation test)."""
    distribution: Literal["paper", "robot"] = "paper"
    """Scene types and camera trajectories (``mix.py``): paper = objects apart on a table seen along 1.5–2.5 m
    orbits (Eqs. 7–9); robot = tables, bins and piles, mostly approached by a wrist camera from 0.8 to 0.3 m."""
    library: LibraryConfig = LibraryConfig()
    scene: SceneConfig = SceneConfig()
    bin: BinConfig = BinConfig()
    pile: PileConfig = PileConfig()
    render: RenderConfig = RenderConfig()
    orbit: OrbitConfig = OrbitConfig()
    wrist: ApproachConfig = ApproachConfig()
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    """Train/val/test fractions of scenes (by index hash). Objects are always split 0.8/0.1/0.1 by id hash
    and a scene only uses objects of its own split, so `0 0 1` makes a test-only set of unseen objects."""

    def __post_init__(self) -> None:
        for name in ("scenes", "frames", "trajectories_per_scene", "workers", "scenes_per_shard"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if abs(sum(self.split_fractions) - 1) > 1e-6:
            raise ValueError(f"split_fractions must sum to 1, got {self.split_fractions}")
        if self.holdout_family and not self.object_split:
            raise ValueError(f"--holdout-family {' '.join(self.holdout_family)} needs the object split: with "
                             "--no-object-split every scene uses every object, the held-out ones included")

    @property
    def library_seed(self) -> int:
        """Seed of the objects: ``library.seed``, else the data set's."""
        return self.seed if self.library.seed is None else self.library.seed

    @property
    def n_shards(self) -> int:
        return -(-self.scenes // self.scenes_per_shard)

    def to_json(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self), default=str))


@dataclass
class Progress:
    """What a finished unit of work reports to the caller (the CLI draws the bar)."""

    stage: str
    done: int
    total: int
    skipped: bool = False
    timings: dict[str, float] = field(default_factory=dict)


def scene_split(cfg: GenerateConfig, index: int) -> str:
    return split_of(f"scene-{cfg.seed}-{index}", cfg.split_fractions)


def check_scene_splits(cfg: GenerateConfig) -> None:
    """Refuse, before anything is written, a data set too small to give each split of nonzero fraction a scene:
    `tsgrasp evaluate` and validation would only find out that there is no test or val scene after the run."""
    wanted = {s for s, f in zip(SPLITS, cfg.split_fractions, strict=True) if f > 0}
    have = {scene_split(cfg, i) for i in range(cfg.scenes)}
    empty = [s for s in SPLITS if s in wanted - have]
    if not empty:
        return
    enough, seen = None, set(have)
    for n in range(cfg.scenes + 1, 100_000):
        seen.add(scene_split(cfg, n - 1))
        if wanted <= seen:
            enough = n
            break
    keep = [s for s in SPLITS if s in wanted and s not in empty]
    # the empty splits' share goes to the first split that has scenes, so the suggestion sums to 1
    moved = {s: f for s, f in zip(SPLITS, cfg.split_fractions, strict=True) if s not in empty}
    moved[keep[0]] += sum(f for s, f in zip(SPLITS, cfg.split_fractions, strict=True) if s in empty)
    without = " ".join(f"{moved.get(s, 0.0):g}" for s in SPLITS)
    fractions = " ".join(f"{f:g}" for f in cfg.split_fractions)
    more = (f"pass --scenes {enough} (the fewest that give every split a scene with --seed {cfg.seed})" if enough
            else "pass more --scenes")
    raise ValueError(f"{cfg.scenes} scenes at --split-fractions {fractions} give no {' and no '.join(empty)} scene "
                     f"(a scene's split is drawn from a hash of its index): {more}, or make a set without it: "
                     f"--split-fractions {without}")


def check_splits(cfg: GenerateConfig) -> None:
    """With ``object_split``, refuse (before rendering anything) scenes of a split no object belongs to:
    they used to fall back to every object silently, mixing test objects into training scenes."""
    if not cfg.object_split:
        return
    families = library_families(cfg.out / "objects")
    # objects of splits no scene uses are never built (library_indices), but their families exist
    known = set(families.values()) | planned_families(cfg)
    unknown = sorted(set(cfg.holdout_family) - known)
    if unknown:
        raise ValueError(f"--holdout-family {' '.join(unknown)}: no library object is of that family; the library "
                         f"has {', '.join(sorted(known))}")
    have = {object_split(i, f, cfg.holdout_family) for i, f in families.items()}
    missing = sorted({scene_split(cfg, i) for i in range(cfg.scenes)} - have)
    if missing:
        raise ValueError(f"scenes of split {missing} need objects of that split, but none of the {len(families)} "
                         "library objects is in it (objects are split 0.8/0.1/0.1 by a hash of their id): add objects, "
                         "pass --no-object-split to let every scene use every object, or set --split-fractions so no "
                         "scene falls in that split")


# -- workers: module-level state is per process, set once by the initializer ------------------------

_LIB: dict[str, list] = {}


def _init_worker(objects_dir: str, holdout: tuple[str, ...] = ()) -> None:
    import torch

    torch.set_num_threads(1)  # one worker per core; torch's own threads would oversubscribe
    everything = load_library(Path(objects_dir), holdout=holdout)
    _LIB.clear()
    for obj in everything:
        _LIB.setdefault(object_split(obj.object_id, obj.family, holdout), []).append(obj)


def _library_task(args: tuple[int, LibraryConfig, int, str]) -> tuple[str | None, list[tuple[int, str]]]:
    index, lib_cfg, seed, out = args
    import torch

    torch.set_num_threads(1)
    with collect_logs(f"library object {index}") as lines:  # a worker's log lines are re-logged by the parent
        object_id = make_library_object(index, lib_cfg, seed, Path(out))
    return object_id, lines


def make_scene(cfg: GenerateConfig, index: int, timings: dict[str, float]) -> SceneRecord:
    import time

    split = scene_split(cfg, index)
    rng = np.random.default_rng([cfg.seed, 1, index])
    t0 = time.perf_counter()
    objects = _LIB.get(split, []) if cfg.object_split else [o for objs in _LIB.values() for o in objs]
    if not objects:  # check_splits refuses this before any work; never fall back to other splits' objects
        raise ValueError(f"scene {index} is in split {split!r}, which has no library objects")
    mix = DISTRIBUTIONS[cfg.distribution]
    scene = compose_scene(draw(mix.scenes, rng), objects, rng, cfg.scene, cfg.bin, cfg.pile)
    t1 = time.perf_counter()
    rays = RayScene(scene_mesh(scene, cfg.scene))  # one ray structure for every trajectory of the scene
    trajs = []
    for _ in range(cfg.trajectories_per_scene):
        kind = draw(mix.trajectories, rng)
        poses, render = sample_views(kind, scene, rng, cfg)
        trajs.append(TrajectoryRecord(render_trajectory(rays, poses, rng, render), poses, render.camera.K, kind))
    t2 = time.perf_counter()
    timings["scene"] = timings.get("scene", 0.0) + t1 - t0
    timings["render"] = timings.get("render", 0.0) + t2 - t1
    return SceneRecord(index, split, scene, trajs)


def _shard_task(args: tuple[GenerateConfig, int]) -> tuple[int, dict[str, float]]:
    import time

    cfg, shard = args
    timings: dict[str, float] = {}
    records = [make_scene(cfg, i, timings) for i in shard_scenes(cfg, shard)]
    t = time.perf_counter()
    write_shard(shard_path(cfg.out, shard), records)
    timings["write"] = time.perf_counter() - t
    return shard, timings


def build_library(cfg: GenerateConfig, pool: mp.pool.Pool | None) -> Iterator[Progress]:
    objects_dir = cfg.out / "objects"
    if cfg.library.cache is not None:
        record = library_record(cfg.to_json()["library"], cfg.library_seed)
        link_objects(objects_dir, library_dir(cfg.library.cache, record))
    objects_dir.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(objects_dir)
    lib = cfg.library
    if lib.mesh_dir is not None:
        yield from import_mesh_dir(cfg, pool, objects_dir)
        return
    if lib.acronym_dir is not None:
        total = len(list((Path(lib.acronym_dir) / "grasps").glob("*.h5")))
        for i, _ in enumerate(import_acronym(lib, objects_dir)):
            yield Progress("objects", i + 1, total)
        return
    tasks = [(i, lib, cfg.library_seed, str(objects_dir)) for i in library_indices(cfg)]
    results = pool.imap_unordered(_library_task, tasks) if pool else map(_library_task, tasks)
    for i, (_, lines) in enumerate(results):
        for level, line in lines:
            log.log(level, "%s", line)
        yield Progress("objects", i + 1, len(tasks))


def planned_families(cfg: GenerateConfig) -> set[str]:
    """Families of the procedural library a config describes, built or not (none for imported meshes)."""
    lib = cfg.library
    if lib.mesh_dir is not None or lib.acronym_dir is not None:
        return set()
    return {procedural_family(i) for i in range(lib.n_objects)}


def library_indices(cfg: GenerateConfig) -> list[int]:
    """Library objects to build: with the object split, only procedural objects of a split some scene uses.
    A test-only set needs just its ~10 % test objects, so a large library (many unseen shapes to test on)
    costs a tenth of its size; pybullet's random_urdfs are always kept (their ids are known only once built)."""
    lib = cfg.library
    indices = range(lib.n_objects + lib.n_random_urdfs)
    if not cfg.object_split:
        return list(indices)
    wanted = {scene_split(cfg, i) for i in range(cfg.scenes)}
    return [i for i in indices if i >= lib.n_objects
            or object_split(procedural_id(i, cfg.library_seed), procedural_family(i), cfg.holdout_family) in wanted]


def _user_mesh_task(task: tuple) -> tuple[str | None, list[tuple[int, str]]]:
    import torch

    torch.set_num_threads(1)
    return import_user_mesh(task)


def import_mesh_dir(cfg: GenerateConfig, pool: mp.pool.Pool | None, objects_dir: Path) -> Iterator[Progress]:
    """Import and label ``--library.mesh-dir`` on the worker pool; each mesh's log lines (rescales, skips,
    sampler warnings) are logged here, naming the file."""
    tasks = user_mesh_tasks(cfg.library, cfg.library_seed, objects_dir)
    results = pool.imap_unordered(_user_mesh_task, tasks) if pool else map(import_user_mesh, tasks)
    kept = 0
    for i, (object_id, lines) in enumerate(results):
        for level, line in lines:
            log.log(level, "%s", line)
        kept += object_id is not None
        yield Progress("objects", i + 1, len(tasks))
    if kept == 0:
        raise ValueError(f"none of the {len(tasks)} meshes under {cfg.library.mesh_dir} is usable (see the "
                         "warnings above for each file's reason)")


THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def worker_pool(ctx, workers: int, initializer=None, initargs: tuple = ()) -> mp.pool.Pool:
    """A pool of single-threaded workers: spawned children read the BLAS/OpenMP thread variables when numpy
    and torch load, before any initializer runs, so they are set to 1 while the pool starts (one worker per
    core; a BLAS pool per worker would oversubscribe the cores)."""
    import os

    saved = {k: os.environ.get(k) for k in THREAD_VARIABLES}
    os.environ.update(dict.fromkeys(THREAD_VARIABLES, "1"))
    try:
        return ctx.Pool(workers, initializer=initializer, initargs=initargs)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def generate(cfg: GenerateConfig) -> Iterator[Progress]:
    """Run generation, yielding a ``Progress`` after each object and shard (so callers can draw bars)."""
    if (cfg.out / "meta.json").exists():
        check_meta(cfg)  # resuming: a changed config is the clearer refusal
    check_scene_splits(cfg)  # before a new set writes anything
    if cfg.out.exists() and not cfg.out.is_dir():
        raise ValueError(f"--out {cfg.out}: exists and is a file; expected a data set directory (new or resumed)")
    check_foreign_files(cfg.out)
    cfg.out.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(cfg.out)
    made_by = check_meta(cfg)
    (cfg.out / "shards").mkdir(exist_ok=True)
    clean_stale_temps(cfg.out / "shards")
    ctx = mp.get_context("spawn")
    pool = worker_pool(ctx, cfg.workers) if cfg.workers > 1 else None
    try:
        yield from build_library(cfg, pool)
        if pool is not None:
            pool.close()
            pool.join()
        check_splits(cfg)
        todo = [s for s in range(cfg.n_shards) if not shard_done(cfg, s)]
        check_format(cfg, made_by, todo)
        done = cfg.n_shards - len(todo)
        if done:
            yield Progress("shards", done, cfg.n_shards, skipped=True)
        objects_dir = str(cfg.out / "objects")
        if cfg.backend == "ray":
            from .ray_backend import run_shards

            results = run_shards(cfg, todo)
        elif cfg.workers > 1:
            pool = worker_pool(ctx, cfg.workers, _init_worker, (objects_dir, cfg.holdout_family))
            results = pool.imap_unordered(_shard_task, [(cfg, s) for s in todo])
        else:
            _init_worker(objects_dir, cfg.holdout_family)
            results = map(_shard_task, [(cfg, s) for s in todo])
        for _, timings in results:
            done += 1
            yield Progress("shards", done, cfg.n_shards, timings=timings)
    finally:
        if pool is not None:
            pool.terminate()


def write_preview(out: Path, split: str | None = None, index: int = 0) -> Path:
    """``out/preview.png``: depth frames, the fused cloud coloured by label and GT grasps of one example."""
    from ..viz import plot_example
    from .dataset import DatasetConfig, GraspDataset
    from .shards import read_trajectory

    meta = json.loads((Path(out) / "meta.json").read_text())
    ds = GraspDataset(out, split, DatasetConfig(frames=meta["config"]["frames"]))
    example = {k: v.numpy() for k, v in ds[index].items()}
    path, scene_key, traj_key, start = ds.index[index]
    frames = slice(start, start + ds.cfg.frames)
    example["depth"] = read_trajectory(ds._file(path), scene_key, traj_key, frames)["depth"]
    return plot_example(example, Path(out) / "preview.png", title=f"{scene_key}/{traj_key}")
