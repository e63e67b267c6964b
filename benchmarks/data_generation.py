"""Data-generation throughput: the object stage per object and four-frame examples per hour, by stage.

Part 1 times the object stage in this process (1 thread) per step: mesh making, grasp labelling (antipodal
sampling + gripper collision test), stable poses, writing the object files; two objects of every family.
Part 2 times the scene stage per step on that library: scene layout (placement or settling, plus the scene
grasp filter), rendering, the shard write, and the labels a training example computes when it is read.
Part 3 runs the real ``generate`` with ``--workers`` processes on a library built beforehand (shared through
``--library.cache``, so the object stage is excluded) and reports wall-clock examples per hour.

    python benchmarks/data_generation.py [--scenes 40] [--workers 2] [--distribution paper|robot]

The load average is printed before and after: other processes on the machine slow every number.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from tsgrasp.data.dataset import DatasetConfig, make_example
from tsgrasp.data.families import FAMILIES, procedural_family
from tsgrasp.data.generate import GenerateConfig, generate
from tsgrasp.data.grasps import sample_object_grasps
from tsgrasp.data.layouts import BinConfig, PileConfig
from tsgrasp.data.library import LibraryConfig, save_object
from tsgrasp.data.mix import DISTRIBUTIONS, compose_scene, draw, sample_views
from tsgrasp.data.objects import make_procedural
from tsgrasp.data.poses import compute_stable_poses
from tsgrasp.data.render import RayScene, render_trajectory
from tsgrasp.data.scenes import LibraryObject, SceneConfig, scene_mesh
from tsgrasp.data.shards import SceneRecord, TrajectoryRecord, write_shard


def time_objects(n_objects: int, out: Path) -> tuple[dict[str, float], list[LibraryObject]]:
    t = dict.fromkeys(("mesh", "grasps", "stable poses", "files"), 0.0)
    lib = []
    for i in range(n_objects):
        t0 = time.perf_counter()
        oid, mesh = make_procedural(i, 0)
        t1 = time.perf_counter()
        grasps = sample_object_grasps(mesh, np.random.default_rng([0, 7, i]))
        t2 = time.perf_counter()
        poses, probs = compute_stable_poses(mesh)
        t3 = time.perf_counter()
        save_object(out, oid, mesh, grasps, procedural_family(i), (poses, probs))
        t4 = time.perf_counter()
        for k, dt in zip(t, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            t[k] += dt
        lib.append(LibraryObject(oid, mesh, grasps, poses, probs, procedural_family(i)))
    return t, lib


def time_scenes(lib: list[LibraryObject], n_scenes: int, trajs: int, cfg: GenerateConfig) -> dict[str, float]:
    t = dict.fromkeys(("layout", "render", "write", "labels (at read)"), 0.0)
    mix = DISTRIBUTIONS[cfg.distribution]
    records = []
    for s in range(n_scenes):
        rng = np.random.default_rng(s)
        t0 = time.perf_counter()
        scene = compose_scene(draw(mix.scenes, rng), lib, rng, SceneConfig(), BinConfig(), PileConfig())
        t1 = time.perf_counter()
        rays = RayScene(scene_mesh(scene))
        trajectories = []
        for _ in range(trajs):
            kind = draw(mix.trajectories, rng)
            poses, render = sample_views(kind, scene, rng, cfg)
            trajectories.append(TrajectoryRecord(render_trajectory(rays, poses, rng, render), poses, render.camera.K,
                                                 kind))
        t2 = time.perf_counter()
        for tr in trajectories:
            rec = {"depth": tr.depth, "T_world_cams": tr.T_world_cams, "K": tr.K, "grasps": scene.grasps,
                   "contacts": scene.contacts}
            make_example(rec, DatasetConfig(frames=cfg.frames), rng)
        t3 = time.perf_counter()
        t["layout"] += t1 - t0
        t["render"] += t2 - t1
        t["labels (at read)"] += t3 - t2
        records.append(SceneRecord(s, "train", scene, trajectories))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        for k in range(0, len(records), 10):
            write_shard(Path(d) / f"shard-{k}.h5", records[k : k + 10])
        t["write"] = time.perf_counter() - t0
    return t


def end_to_end(cache: Path, out: Path, scenes: int, workers: int, trajs: int, n_objects: int,
               distribution: str) -> float:
    """Seconds of the scene stage of ``generate`` (the library is built first, outside the clock)."""
    lib = LibraryConfig(n_objects=n_objects, cache=cache, seed=0)
    base = dict(scenes=scenes, workers=workers, trajectories_per_scene=trajs, distribution=distribution,
                scenes_per_shard=max(1, scenes // (4 * workers)), library=lib, object_split=False,
                split_fractions=(1.0, 0.0, 0.0))
    for _ in generate(GenerateConfig(out=out / "warm", **{**base, "scenes": 1})):
        pass  # builds the cached library
    t0 = time.perf_counter()
    for _ in generate(GenerateConfig(out=out / "timed", **base)):
        pass
    return time.perf_counter() - t0


def print_table(title: str, t: dict[str, float], units: dict[str, tuple[int, str]]) -> None:
    print(f"\n{title}")
    print(f"{'stage':<18}{'total s':>9}{'per unit':>12}  unit")
    for k, v in t.items():
        n, unit = units[k]
        print(f"{k:<18}{v:>9.2f}{1000 * v / n:>9.1f} ms  per {unit}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=2 * len(FAMILIES))
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--trajectories", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--distribution", choices=sorted(DISTRIBUTIONS), default="paper")
    args = ap.parse_args()
    torch.set_num_threads(1)
    frames = 4
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; distribution {args.distribution}")
    cfg = GenerateConfig(frames=frames, distribution=args.distribution)
    with tempfile.TemporaryDirectory() as d:
        t_obj, lib = time_objects(args.objects, Path(d))
    print_table(f"Part 1 - object stage, one process, {args.objects} objects ({len(FAMILIES)} families)", t_obj,
                dict.fromkeys(t_obj, (args.objects, "object")))
    print(f"object stage: {sum(t_obj.values()) / args.objects:.3f} s per object")

    n_ex = args.scenes * args.trajectories
    t = time_scenes(lib, args.scenes, args.trajectories, cfg)
    units = {"layout": (args.scenes, "scene"), "render": (n_ex, "example"), "write": (n_ex, "example"),
             "labels (at read)": (n_ex, "example")}
    print_table(f"Part 2 - scene stage, one process, {args.scenes} scenes x {args.trajectories} trajectories x "
                f"{frames} frames, 300x300", t, units)
    per_example = (t["layout"] + t["render"] + t["write"]) / n_ex
    print(f"generation cost per example (labels are computed when an example is read): {1000 * per_example:.0f} ms"
          f" -> {3600 / per_example:,.0f} examples/hour/core")

    with tempfile.TemporaryDirectory() as d:
        wall = end_to_end(Path(d) / "cache", Path(d), args.scenes, args.workers, args.trajectories, args.objects,
                          args.distribution)
    print(f"\nPart 3 - `generate --workers {args.workers}` end to end on a cached {args.objects}-object library: "
          f"{n_ex} examples in {wall:.1f} s")
    print(f"throughput: {3600 * n_ex / wall:,.0f} four-frame examples/hour (objects excluded)")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
