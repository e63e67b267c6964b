"""Model latency on this CPU: TSGrasp-1 (one frame), TSGrasp-4 (4-frame window) and Contact-GraspNet, one run.

Input: a generated cluttered scene rendered along a 4-frame orbit, 45 000 points per frame (paper setting),
in the newest camera frame. Times cover raw points → per-point grasps (voxelization + hashing + backbone +
heads + decoding for TSGrasp; resampling + PointNet++ + heads + decoding for CGN). Also: one training step
of each CPU preset, and the stem-kernel choice (3 vs 5) for the 4-D U-Net.

    python benchmarks/model.py [--reps 5] [--threads 2] [--points 45000] [--sections models,stem,train]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from tsgrasp.data.dataset import DatasetConfig, make_example
from tsgrasp.eval.methods import Method
from tsgrasp.model.pretrained import available, load_pretrained
from tsgrasp.stream.run import DemoSceneConfig, demo_recording
from tsgrasp.train.presets import get_preset
from tsgrasp.train.tasks import build_task


def window(points_per_frame: int) -> tuple[list[torch.Tensor], dict]:
    rec, scene = demo_recording(DemoSceneConfig(frames=4, n_objects=10))
    raw = {"depth": rec.depth.astype(np.float32) * rec.depth_unit, "T_world_cams": rec.T_world_cams, "K": rec.K,
           "grasps": scene.grasps, "contacts": scene.contacts}
    ex = make_example(raw, DatasetConfig(frames=4, points_per_frame=points_per_frame), np.random.default_rng(0))
    return [ex["points"][t][ex["point_valid"][t]] for t in range(4)], ex


def time_call(fn, reps: int) -> tuple[float, float]:
    fn()  # warm-up (allocator, lookup tables)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), (statistics.stdev(ts) if len(ts) > 1 else 0.0)


def model_for(name: str, preset: str) -> torch.nn.Module:
    if name in available():
        return load_pretrained(name)
    return build_task(get_preset(preset).model, get_preset(preset).loss).net.eval()


SECTIONS = ("models", "stem", "train")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--points", type=int, default=45000)
    ap.add_argument("--sections", default=",".join(SECTIONS), help=f"comma-separated subset of {SECTIONS}")
    args = ap.parse_args()
    sections = args.sections.split(",")
    if unknown := set(sections) - set(SECTIONS):
        ap.error(f"--sections: unknown {sorted(unknown)}; expected a subset of {SECTIONS}")
    torch.set_num_threads(args.threads)
    frames, ex = window(args.points)
    print(f"torch {torch.__version__}, {args.threads} threads, {sum(len(f) for f in frames)} points in the window "
          f"({len(frames[-1])} in the newest frame)")
    if "models" in sections:
        models_section(frames, args.reps)
    if "stem" in sections:
        stem_section(frames, args.reps)
    if "train" in sections:
        train_section(ex, args.reps)


def models_section(frames: list[torch.Tensor], reps: int) -> None:
    rows = []
    methods = [("tsgrasp-1", "tsgrasp-1-cpu"), ("tsgrasp-4", "tsgrasp-4-cpu"), ("contact-graspnet", "cgn-cpu")]
    for name, preset in methods:
        m = Method(name, model_for(name, preset))
        med, sd = time_call(lambda m=m: m.predict(frames, torch.Generator().manual_seed(0)), reps)
        rows.append((name + ("" if name in available() else " (untrained)"), med, sd))
    for name, preset in (("tsgrasp-4 paper widths", "tsgrasp-4-paper"),):
        m = Method(name, build_task(get_preset(preset).model, get_preset(preset).loss).net.eval())
        med, sd = time_call(lambda m=m: m.predict(frames), max(2, reps // 2))
        rows.append((name, med, sd))
    cgn = rows[2][1]
    print("\n| model | median s | std s | / CGN |\n|---|---|---|---|")
    for name, med, sd in rows:
        print(f"| {name} | {med:.3f} | {sd:.3f} | {med / cgn:.2f} |")
    print(f"\nratios (paper, RTX 2060: 0.35 and 1.05): TSGrasp-1 / CGN = {rows[0][1] / cgn:.2f}, "
          f"TSGrasp-4 / CGN = {rows[1][1] / cgn:.2f}")


def stem_section(frames: list[torch.Tensor], reps: int) -> None:
    print("\nstem kernel of the 4-D cpu U-Net (forward on the window, untrained weights):")
    print("| stem | median s |\n|---|---|")
    import dataclasses

    base = get_preset("tsgrasp-4-cpu")
    for k in (3, 5):
        model_cfg = dataclasses.replace(base.model, unet=dataclasses.replace(base.model.unet, stem_kernel=k))
        m = Method(f"stem {k}", build_task(model_cfg, base.loss).net.eval())
        med, _ = time_call(lambda m=m: m.predict(frames), max(2, reps // 2))
        print(f"| {k}^4 = {k ** 4} taps | {med:.3f} |")


def train_section(ex: dict, reps: int) -> None:
    print("\none training step (batch of the preset's size, this window repeated):")
    print("| preset | batch | median s |\n|---|---|---|")
    for preset in ("tsgrasp-4-cpu", "tsgrasp-1-cpu", "cgn-cpu"):
        p = get_preset(preset)
        task = build_task(p.model, p.loss)
        opt = torch.optim.Adam(task.parameters(), 1e-4)
        T = p.data.frames
        pts = ex["points"][-T:, : p.data.points_per_frame]
        batch = {"points": pts[None].repeat(p.batch_size, 1, 1, 1),
                 "point_valid": ex["point_valid"][-T:, : p.data.points_per_frame][None].repeat(p.batch_size, 1, 1)}
        for k in ("labels", "grasp_index", "width"):
            batch[k] = ex[k][-T:, : p.data.points_per_frame][None].repeat(p.batch_size, 1, 1)
        batch["grasps"] = [ex["grasps"]] * p.batch_size

        def step(task=task, opt=opt, batch=batch):
            loss = task(batch)["total"]
            opt.zero_grad()
            loss.backward()
            opt.step()

        med, _ = time_call(step, max(2, reps // 2))
        print(f"| {preset} | {p.batch_size} | {med:.3f} |")


if __name__ == "__main__":
    main()
