"""Physics grasp trials per second on this machine (``tsgrasp.sim``): one box alone, and a generated
cluttered tabletop scene, serial and over 2 worker processes. Prints a table.

    python benchmarks/sim_trials.py [--trials 40]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from tsgrasp.data.generate import GenerateConfig, generate
from tsgrasp.data.grasps import GraspSamplerConfig
from tsgrasp.data.library import LibraryConfig
from tsgrasp.data.render import RenderConfig
from tsgrasp.sim import GraspSimulator, SceneObjects, SimConfig, SimObject, TrialJob, decompose, run_jobs
from tsgrasp.sim.audit import stored_scenes


def box_job(n: int) -> TrialJob:
    """Top-down grasps on a box alone on the table, jittered so trials differ."""
    rng = np.random.default_rng(0)
    T_obj = np.eye(4)
    T_obj[2, 3] = 0.06
    grasps = np.tile(np.eye(4), (n, 1, 1))
    grasps[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down, baseline along x
    grasps[:, :3, 3] = np.c_[rng.uniform(-0.01, 0.01, (n, 2)), np.full(n, 0.08 + SimConfig().gripper.depth)]
    box = SimObject("box", decompose(trimesh.creation.box(extents=[0.04, 0.08, 0.12])), T_obj)
    return TrialJob([box], grasps)


def scene_job(root: Path, n: int) -> TrialJob:
    scene = stored_scenes(root, 1)[0]
    objects = SceneObjects(root)(scene["object_ids"], scene["T_world_objs"])
    grasps = scene["grasps"]
    return TrialJob(objects, grasps[np.arange(n) % len(grasps)])


def rate(jobs: list[TrialJob], workers: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    res = run_jobs(jobs, SimConfig(), workers)
    dt = time.perf_counter() - t0
    n = sum(len(r) for r in res)
    return n / dt, sum(r.success for rr in res for r in rr) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40, help="trials per job")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        cfg = GenerateConfig(out=Path(tmp) / "data", scenes=1, frames=1, trajectories_per_scene=1, seed=0,
                             library=LibraryConfig(n_objects=20, grasps=GraspSamplerConfig(n_candidates=500)),
                             render=RenderConfig(width=64, height=64), split_fractions=(1.0, 0.0, 0.0))
        for _ in generate(cfg):
            pass
        scene = scene_job(cfg.out, args.trials)
        box = box_job(args.trials)
        t0 = time.perf_counter()
        GraspSimulator(scene.objects)
        compile_s = time.perf_counter() - t0
        rows = []
        for name, job in (("box alone", box), (f"tabletop scene ({len(scene.objects)} objects)", scene)):
            for workers in (1, 2):
                per_s, success = rate([job] * (2 * workers), workers)
                rows.append((name, workers, per_s, success))
    print(f"\nscene model compile: {1000 * compile_s:.1f} ms")
    print("| setting | workers | trials / s | ms / trial | success |\n|---|---|---|---|---|")
    for name, workers, per_s, success in rows:
        print(f"| {name} | {workers} | {per_s:.1f} | {1000 / per_s:.1f} | {success:.2f} |")


if __name__ == "__main__":
    main()
