"""Data-generation throughput: four-frame examples per hour on this machine, with a per-stage breakdown.

Part 1 times each stage in this process (1 core) on the same objects and scenes:
objects (mesh making), grasps (antipodal labelling), placement (+ scene grasp filtering), render,
labels (point sampling + KD-tree labels, done when an example is read), write (HDF5 shard).
Part 2 runs the real ``generate`` with --workers 2 end to end and reports wall-clock examples per hour.

    python benchmarks/data_generation.py [--scenes 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from tsgrasp.data.dataset import DatasetConfig, make_example
from tsgrasp.data.generate import GenerateConfig, generate
from tsgrasp.data.grasps import sample_object_grasps
from tsgrasp.data.library import LibraryConfig
from tsgrasp.data.objects import make_procedural
from tsgrasp.data.render import RenderConfig, render_trajectory
from tsgrasp.data.scenes import LibraryObject, SceneConfig, build_scene, compute_stable_poses, scene_mesh
from tsgrasp.data.shards import SceneRecord, TrajectoryRecord, write_shard
from tsgrasp.geometry import sample_orbit


def time_stages(n_objects: int, n_scenes: int, trajs: int, frames: int) -> dict[str, float]:
    t = {k: 0.0 for k in ("objects", "grasps", "placement", "render", "labels", "write")}
    lib = []
    for i in range(n_objects):
        t0 = time.perf_counter()
        oid, mesh = make_procedural(i, 0)
        t1 = time.perf_counter()
        grasps = sample_object_grasps(mesh, np.random.default_rng(i))
        poses, probs = compute_stable_poses(mesh)
        t2 = time.perf_counter()
        t["objects"] += t1 - t0
        t["grasps"] += t2 - t1
        lib.append(LibraryObject(oid, mesh, grasps, poses, probs))
    render = RenderConfig()
    records = []
    for s in range(n_scenes):
        rng = np.random.default_rng(s)
        t0 = time.perf_counter()
        scene = build_scene(lib, rng, SceneConfig())
        t1 = time.perf_counter()
        mesh = scene_mesh(scene)
        trajectories = []
        for _ in range(trajs):
            poses = sample_orbit(frames, rng)
            trajectories.append(TrajectoryRecord(render_trajectory(mesh, poses, rng, render), poses, render.camera.K))
        t2 = time.perf_counter()
        for tr in trajectories:
            rec = {
                "depth": tr.depth,
                "T_world_cams": tr.T_world_cams,
                "K": tr.K,
                "grasps": scene.grasps,
                "contacts": scene.contacts,
            }
            make_example(rec, DatasetConfig(frames=frames), rng)
        t3 = time.perf_counter()
        t["placement"] += t1 - t0
        t["render"] += t2 - t1
        t["labels"] += t3 - t2
        records.append(SceneRecord(s, "train", scene, trajectories))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        for k in range(0, len(records), 10):
            write_shard(Path(d) / f"shard-{k}.h5", records[k : k + 10])
        t["write"] = time.perf_counter() - t0
    return t


def end_to_end(scenes: int, workers: int, trajs: int, n_objects: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as d:
        cfg = GenerateConfig(
            out=Path(d),
            scenes=scenes,
            workers=workers,
            trajectories_per_scene=trajs,
            scenes_per_shard=max(1, scenes // (2 * workers)),
            library=LibraryConfig(n_objects=n_objects),
        )
        t0 = time.perf_counter()
        t_lib = None
        for p in generate(cfg):
            if p.stage == "objects" and p.done == p.total:
                t_lib = time.perf_counter() - t0
        return t_lib or 0.0, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=30)
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--trajectories", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    frames = 4
    t = time_stages(args.objects, args.scenes, args.trajectories, frames)
    n_ex = args.scenes * args.trajectories
    print(
        f"\nPart 1 — one process, {args.objects} objects, {args.scenes} scenes x {args.trajectories} "
        f"trajectories x {frames} frames, 300x300"
    )
    print(f"{'stage':<12}{'total s':>10}{'per unit':>14}  unit")
    units = {
        "objects": args.objects,
        "grasps": args.objects,
        "placement": args.scenes,
        "render": n_ex,
        "labels": n_ex,
        "write": n_ex,
    }
    names = {
        "objects": "object",
        "grasps": "object",
        "placement": "scene",
        "render": "example",
        "labels": "example",
        "write": "example",
    }
    for k, v in t.items():
        print(f"{k:<12}{v:>10.2f}{1000 * v / units[k]:>11.1f} ms  per {names[k]}")
    per_example = (t["placement"] + t["render"] + t["write"]) / n_ex
    print(
        f"generation cost per example (library built once, labels at load time): {1000 * per_example:.0f} ms"
        f" -> {3600 / per_example:,.0f} examples/hour/core"
    )

    t_lib, t_all = end_to_end(args.scenes, args.workers, args.trajectories, args.objects)
    scenes_time = t_all - t_lib
    print(
        f"\nPart 2 — `generate` end to end with {args.workers} workers: library {t_lib:.1f} s "
        f"({args.objects} objects), scenes {scenes_time:.1f} s for {n_ex} examples"
    )
    print(
        f"throughput (scenes stage): {3600 * n_ex / scenes_time:,.0f} four-frame examples/hour; "
        f"including the library: {3600 * n_ex / t_all:,.0f}/hour"
    )


if __name__ == "__main__":
    main()
