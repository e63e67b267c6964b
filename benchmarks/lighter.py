"""What a lighter TSGrasp-1 would buy: one push of the TSGrasp-1 architecture at coarser voxels and narrower
layers, stage by stage, beside Contact-GraspNet, in one run.

Issue 14 asks for TSGrasp-1 <= 0.25 x CGN per streamed frame. TSGrasp-1 does ~1.9x CGN's arithmetic, so the
obvious lever is a lighter network; this measures how far one would move a push before anyone spends
training time on it. Two directions: coarser voxels (fewer sites at every level of the U-Net) and narrower
layers (fewer products per site). These are timings only: the coarser-voxel rows run the shipped TSGrasp-1
weights at a voxel size they were not trained for, the narrower rows random weights. Backbone times do not
depend on weight values; the heads run only where the confidence reaches the selection threshold, so their
time (and the selection's) on those rows is indicative only.

Columns: median ms per push (raw 300x300 depth in, selected grasps out, as ``benchmarks/stream.py``), the
detector's own stage times (points, voxelize, backbone, heads, selection; CGN's network is one "model"
stage), the backbone split into building the kernel maps and everything else (the newest frame's backbone
run twice on one sparse tensor: the second run finds every map cached), GFLOP per push
(``torch.utils.flop_counter``), sites at the finest level, and the push's ratio to CGN's.

Every row is measured in ``--rounds`` interleaved rounds and each number is the lower of its rounds' medians
(this machine is shared: one round can catch another tenant's burst).

The bound: the same run times this CPU's dense fp32 matrix product (2048^3, and the finest level's
36 500 x 32 x 32 shape) at the same threads, and each row's "needs" column is the arithmetic rate its push would
have to sustain, gathers, scatters, maps and selection included, to take the issue's 0.25 x CGN; "/ dense" is
that over the dense rate. A row above 1 cannot meet the target however its overheads are cut.

    python benchmarks/lighter.py [--frames 13] [--threads 2] [--points 45000] [--reps 7] [--rounds 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
import torch

from stream import WARMUP, counted_push  # benchmarks/stream.py (every benchmark runs from the repository root)
from tsgrasp.model.net import TSGraspNet, stamp_window
from tsgrasp.model.pretrained import load_pretrained
from tsgrasp.model.unet import UNetConfig
from tsgrasp.stream import DetectorConfig, GraspDetector
from tsgrasp.stream.run import DemoSceneConfig, demo_recording

STAGES = ("points", "voxelize", "backbone", "heads", "model", "selection")
TARGET = 0.25
"""The issue's TSGrasp-1 / CGN per-frame ratio."""


def scaled(unet: UNetConfig, factor: float) -> UNetConfig:
    """``unet`` with every width multiplied by ``factor`` (at least 4 channels)."""
    def w(c: int) -> int:
        return max(4, round(c * factor))

    return dataclasses.replace(unet, widths=tuple(w(c) for c in unet.widths), init_dim=w(unet.init_dim),
                               out_dim=w(unet.out_dim))


def variant(base: TSGraspNet, voxel_size: float, width: float) -> TSGraspNet:
    """The shipped TSGrasp-1 at another voxel size (its own weights) or width (random weights), in eval mode."""
    unet = base.cfg.unet if width == 1 else scaled(base.cfg.unet, width)
    heads = base.cfg.heads if width == 1 else dataclasses.replace(
        base.cfg.heads, in_dim=unet.out_dim, hidden=max(4, round(base.cfg.heads.hidden * width)))
    model = TSGraspNet(dataclasses.replace(base.cfg, voxel_size=voxel_size, unet=unet, heads=heads))
    if width == 1:
        model.load_state_dict(base.state_dict())
    return model.eval()


def stream(model: torch.nn.Module, rec, args) -> tuple[dict[str, float], GraspDetector]:
    """Push every frame; median total and per-stage ms after warm-up, and the detector (window full)."""
    det = GraspDetector(model, DetectorConfig(max_points_per_frame=args.points, threads=args.threads))
    times: dict[str, list[float]] = {}
    for i, (depth, K, T, stamp) in enumerate(rec.frames()):
        torch.manual_seed(i)  # CGN resamples with the global generator: the same draws in every run
        t0 = time.perf_counter()
        result = det.push(depth, K, T, stamp)
        total = time.perf_counter() - t0
        if i >= WARMUP:
            times.setdefault("total", []).append(total)
            for k, v in result.timings.items():
                times.setdefault(k, []).append(v)
    return {k: 1e3 * float(np.median(v)) for k, v in times.items()}, det


@torch.no_grad()
def backbone_split(model: TSGraspNet, det: GraspDetector, reps: int) -> tuple[float, float, int]:
    """Median ms of building the newest frame's kernel maps and of the rest of its backbone, and its sites."""
    points, t = stamp_window(det.window_in_newest_frame()[-1:], 1)
    maps, rest = [], []
    with det.threads.applied():
        for _ in range(reps):
            x = model.voxelize(points, torch.zeros_like(t), t)
            t0 = time.perf_counter()
            model.backbone(x)
            t1 = time.perf_counter()
            model.backbone(x)  # every kernel map and downsampling is now cached on x
            t2 = time.perf_counter()
            maps.append((t1 - t0) - (t2 - t1))
            rest.append(t2 - t1)
    return 1e3 * float(np.median(maps)), 1e3 * float(np.median(rest)), int(x.coords.shape[0])


def gflop(det: GraspDetector, rec) -> float:
    """GFLOP of one push after warm-up (the detector is reset and refilled)."""
    from torch.utils.flop_counter import FlopCounterMode

    return counted_push(det, rec, FlopCounterMode(display=False)).get_total_flops() / 1e9


def dense_rate(threads: int, reps: int = 5) -> dict[str, float]:
    """Best GFLOP/s of fp32 ``torch.mm`` at a large square shape and at the finest level's ``(36 500, 32) @ (32,
    32)``, at ``threads`` threads."""
    rates = {}
    with torch.no_grad():
        for name, (m, k, n) in {"2048^3": (2048, 2048, 2048), "36500x32x32": (36500, 32, 32)}.items():
            a, b, c = torch.randn(m, k), torch.randn(k, n), torch.empty(m, n)
            calls = max(3, int(4e9 / (2 * m * k * n)))
            best = float("inf")
            for _ in range(reps):
                t0 = time.perf_counter()
                for _ in range(calls):
                    torch.mm(a, b, out=c)
                best = min(best, (time.perf_counter() - t0) / calls)
            rates[name] = 2 * m * k * n / best / 1e9
    return rates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=13)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--points", type=int, default=45000)
    ap.add_argument("--reps", type=int, default=7, help="repetitions of the backbone split")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds over all rows")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rec, _ = demo_recording(DemoSceneConfig(frames=args.frames))
    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, load average {load1:.2f} at start; {len(rec)} frames, "
          f"up to {args.points} points per frame, {args.threads} threads, first {WARMUP} pushes = warm-up\n")
    base = load_pretrained("tsgrasp-1")
    v0 = base.cfg.voxel_size
    rows = {"contact-graspnet (shipped)": load_pretrained("contact-graspnet"),
            f"tsgrasp-1 (shipped, {1e3 * v0:g} mm)": base}
    for vs, w in ((1.5 * v0, 1), (2 * v0, 1), (v0, 0.5), (2 * v0, 0.5), (2 * v0, 0.25)):
        weights = "shipped weights" if w == 1 else "random weights"
        rows[f"tsgrasp-1 at {1e3 * vs:g} mm, width x{w:g} ({weights})"] = variant(base, vs, w)
    best: dict[str, dict[str, float]] = {}
    for _ in range(args.rounds):
        for name, model in rows.items():
            ms, det = stream(model, rec, args)
            if isinstance(model, TSGraspNet):
                ms["maps"], ms["rest"], ms["sites"] = backbone_split(model, det, args.reps)
            ms["gflop"] = gflop(det, rec)
            best[name] = {k: min(v, best.get(name, {}).get(k, v)) for k, v in ms.items()}
    dense = dense_rate(args.threads)
    print("| model | ms per push | / CGN | " + " | ".join(STAGES) + " | backbone: maps | backbone: rest | "
          "finest sites | GFLOP | GFLOP/s | needs GFLOP/s | / dense |\n|---|" + "---|" * (len(STAGES) + 9))
    cgn_ms = best["contact-graspnet (shipped)"]["total"]
    top = max(dense.values())
    for name, ms in best.items():
        cells = [f"{ms['total']:.0f}", f"{ms['total'] / cgn_ms:.2f}"]
        cells += [f"{ms[s]:.0f}" if s in ms else "–" for s in (*STAGES, "maps", "rest")]
        cells += [f"{ms['sites']:.0f}" if "sites" in ms else "–", f"{ms['gflop']:.2f}"]
        needs = ms["gflop"] / (TARGET * cgn_ms / 1e3)
        cells += [f"{ms['gflop'] / ms['total'] * 1e3:.1f}", f"{needs:.0f}", f"{needs / top:.2f}"]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\nThe issue's target, TSGrasp-1 <= {TARGET} x CGN, is {TARGET * cgn_ms:.0f} ms per push on this run.")
    rates = ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in dense.items())
    print(f"Dense fp32 torch.mm on this CPU, same threads: {rates}; '/ dense' divides by the faster ({top:.0f}).")


if __name__ == "__main__":
    main()
