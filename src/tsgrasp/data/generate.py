"""``tsgrasp generate``: object library, then scene shards of depth videos, in parallel and resumable.

Layout of ``DIR``::

    meta.json                 config, seeds, code version (written first; a re-run must match it)
    objects/<id>.ply|.h5      the object library (see ``library.py``)
    shards/shard-00000.h5     ``scenes_per_shard`` scenes each (see ``shards.py``)

Scene ``i`` draws everything from ``default_rng([seed, 1, i])``, so any shard can be (re)made alone by any
worker and the result is identical; a re-run skips shards that exist and finishes the rest.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing as mp
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import tsgrasp

from ..atomic import write_text_atomic
from ..geometry import OrbitConfig, sample_orbit
from .library import LibraryConfig, import_acronym, import_user_meshes, load_library, make_library_object
from .objects import split_of
from .render import RenderConfig, render_trajectory
from .scenes import SceneConfig, build_scene, scene_mesh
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
    """Worker processes."""
    seed: int = 0
    """Seed of everything: objects, scenes, trajectories, noise."""
    scenes_per_shard: int = 10
    """Scenes per shard file (the unit of resumption)."""
    preview: bool = False
    """Write preview.png (a scene, its grasps and depth frames) after generating."""
    object_split: bool = True
    """Scenes use only objects of their own split (False: every object, e.g. to evaluate on your meshes)."""
    library: LibraryConfig = LibraryConfig()
    scene: SceneConfig = SceneConfig()
    render: RenderConfig = RenderConfig()
    orbit: OrbitConfig = OrbitConfig()
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    """Train/val/test fractions of scenes (by index hash). Objects are always split 0.8/0.1/0.1 by id hash
    and a scene only uses objects of its own split, so `0 0 1` makes a test-only set of unseen objects."""

    def __post_init__(self) -> None:
        for name in ("scenes", "frames", "trajectories_per_scene", "workers", "scenes_per_shard"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if abs(sum(self.split_fractions) - 1) > 1e-6:
            raise ValueError(f"split_fractions must sum to 1, got {self.split_fractions}")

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


def check_meta(cfg: GenerateConfig) -> None:
    """Write ``meta.json`` or, when resuming, refuse a config that would mix two data sets."""
    meta_path = cfg.out / "meta.json"
    resumable = {k: v for k, v in cfg.to_json().items() if k not in ("workers", "preview", "scenes")}
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        old_cfg = {k: v for k, v in old["config"].items() if k not in ("workers", "preview", "scenes")}
        if old_cfg != resumable:
            diff = sorted(k for k in resumable if old_cfg.get(k) != resumable[k])
            raise ValueError(f"{cfg.out} was generated with a different config (differs in {diff}); "
                             "use a new --out directory")
    meta = {"config": cfg.to_json(), "seed": cfg.seed, "tsgrasp_version": tsgrasp.__version__, "format": 1}
    write_text_atomic(meta_path, json.dumps(meta, indent=2, sort_keys=True))


def scene_split(cfg: GenerateConfig, index: int) -> str:
    return split_of(f"scene-{cfg.seed}-{index}", cfg.split_fractions)


def clean_stale_temps(directory: Path) -> None:
    for tmp in directory.glob(".*.tmp*"):
        log.info("removing partial file %s left by an interrupted run", tmp.name)
        tmp.unlink()


# -- workers: module-level state is per process, set once by the initializer ------------------------

_LIB: dict[str, list] = {}


def _init_worker(objects_dir: str) -> None:
    import torch

    torch.set_num_threads(1)  # one worker per core; torch's own threads would oversubscribe
    everything = load_library(Path(objects_dir))
    _LIB.clear()
    for obj in everything:
        _LIB.setdefault(split_of(obj.object_id), []).append(obj)


def _library_task(args: tuple[int, LibraryConfig, int, str]) -> str | None:
    index, lib_cfg, seed, out = args
    import torch

    torch.set_num_threads(1)
    return make_library_object(index, lib_cfg, seed, Path(out))


def make_scene(cfg: GenerateConfig, index: int, timings: dict[str, float]) -> SceneRecord:
    import time

    split = scene_split(cfg, index)
    rng = np.random.default_rng([cfg.seed, 1, index])
    t0 = time.perf_counter()
    everything = [o for objs in _LIB.values() for o in objs]
    objects = (_LIB.get(split) or everything) if cfg.object_split else everything
    scene = build_scene(objects, rng, cfg.scene)
    t1 = time.perf_counter()
    mesh = scene_mesh(scene, cfg.scene)
    trajs = []
    for _ in range(cfg.trajectories_per_scene):
        poses = sample_orbit(cfg.frames, rng, cfg.orbit)
        trajs.append(TrajectoryRecord(render_trajectory(mesh, poses, rng, cfg.render), poses, cfg.render.camera.K))
    t2 = time.perf_counter()
    timings["scene"] = timings.get("scene", 0.0) + t1 - t0
    timings["render"] = timings.get("render", 0.0) + t2 - t1
    return SceneRecord(index, split, scene, trajs)


def _shard_task(args: tuple[GenerateConfig, int]) -> tuple[int, dict[str, float]]:
    import time

    cfg, shard = args
    timings: dict[str, float] = {}
    first = shard * cfg.scenes_per_shard
    last = min(first + cfg.scenes_per_shard, cfg.scenes)
    records = [make_scene(cfg, i, timings) for i in range(first, last)]
    t = time.perf_counter()
    write_shard(shard_path(cfg.out, shard), records)
    timings["write"] = time.perf_counter() - t
    return shard, timings


def shard_path(out: Path, shard: int) -> Path:
    return Path(out) / "shards" / f"shard-{shard:05d}.h5"


def build_library(cfg: GenerateConfig, pool: mp.pool.Pool | None) -> Iterator[Progress]:
    objects_dir = cfg.out / "objects"
    objects_dir.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(objects_dir)
    lib = cfg.library
    if lib.mesh_dir is not None or lib.acronym_dir is not None:
        ids = import_user_meshes(lib, cfg.seed, objects_dir) if lib.mesh_dir else import_acronym(lib, objects_dir)
        for i, _ in enumerate(ids):
            yield Progress("objects", i + 1, 0)
        return
    tasks = [(i, lib, cfg.seed, str(objects_dir)) for i in range(lib.n_objects + lib.n_random_urdfs)]
    results = pool.imap_unordered(_library_task, tasks) if pool else map(_library_task, tasks)
    for i, _ in enumerate(results):
        yield Progress("objects", i + 1, len(tasks))


def generate(cfg: GenerateConfig) -> Iterator[Progress]:
    """Run generation, yielding a ``Progress`` after each object and shard (so callers can draw bars)."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    check_meta(cfg)
    (cfg.out / "shards").mkdir(exist_ok=True)
    clean_stale_temps(cfg.out / "shards")
    ctx = mp.get_context("spawn")
    pool = ctx.Pool(cfg.workers) if cfg.workers > 1 else None
    try:
        yield from build_library(cfg, pool)
        if pool is not None:
            pool.close()
            pool.join()
        todo = [s for s in range(cfg.n_shards) if not shard_path(cfg.out, s).exists()]
        done = cfg.n_shards - len(todo)
        if done:
            yield Progress("shards", done, cfg.n_shards, skipped=True)
        objects_dir = str(cfg.out / "objects")
        if cfg.workers > 1:
            pool = ctx.Pool(cfg.workers, initializer=_init_worker, initargs=(objects_dir,))
            results = pool.imap_unordered(_shard_task, [(cfg, s) for s in todo])
        else:
            _init_worker(objects_dir)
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
