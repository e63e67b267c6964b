"""Issue 14: what expressing a window in an older camera's frame (a keyframe) costs a 4-D net in AP.

The paper's formulation voxelizes the window in the newest camera frame (Eq. 5). Keyframe streaming
(``DetectorConfig.keyframe_every``, ``tsgrasp.model.keyframe``) voxelizes it in the frame of the camera that
was newest when the keyframe was taken, up to ``keyframe_every - 1`` frames ago, so that each frame's voxels and
stem output can be kept. For every example this scores the newest frame's points with the window expressed
in the frame of the camera ``age`` frames older than the newest (age 0: the paper's), and prints the pooled
AP per age with its paired bootstrap ratio to age 0. Confidences do not depend on the frame the grasps are
returned in, so nothing is rotated back.

    python scripts/keyframe_accuracy.py --data /work/data/val51 --split val --scenes 100 [--model tsgrasp-4]
        [--ages 0,1,2,3] [--out reports/keyframe/val.md]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from tsgrasp.atomic import atomic_path
from tsgrasp.data.dataset import DatasetConfig, GraspDataset, poses_of
from tsgrasp.eval.metrics import bootstrap_ap, pooled_ap, pr_counts, thresholds
from tsgrasp.eval.scoring import window_of
from tsgrasp.geometry import transform_points
from tsgrasp.model.keyframe import check_keyed
from tsgrasp.model.net import predict_newest
from tsgrasp.model.pretrained import load_pretrained
from tsgrasp.train.presets import TABLETOP_WORKSPACE


def in_keyframe(window: list[torch.Tensor], poses: list[np.ndarray], age: int) -> list[torch.Tensor]:
    """The window (newest camera frame) re-expressed in the frame of the camera ``age`` frames older."""
    T_K_latest = np.linalg.inv(poses[len(poses) - 1 - age])
    return [torch.as_tensor(transform_points(T_K_latest, f.double().numpy()), dtype=torch.float32) for f in window]


def measure(args: argparse.Namespace) -> tuple[dict[int, np.ndarray], int]:
    """Per-frame ``pr_counts`` ``(F, T, 4)`` per age, and the examples scored."""
    ds = GraspDataset(args.data, args.split, DatasetConfig(frames=4, points_per_frame=args.points, seed=args.seed,
                                                           workspace=TABLETOP_WORKSPACE))
    model = load_pretrained(args.model)
    check_keyed(model)
    ths = thresholds()
    counts: dict[int, list[np.ndarray]] = {a: [] for a in args.ages}
    n = min(args.scenes, len(ds))
    for i in range(n):
        ex = ds[i]
        window, poses = window_of(ex), poses_of(ex)
        labels = ex["labels"][-1][ex["point_valid"][-1]].numpy()
        for a in args.ages:
            _, _, conf, _ = predict_newest(model, in_keyframe(window, poses, a))
            counts[a].append(pr_counts(conf.numpy(), labels, ths))
        print(f"\r{i + 1}/{n} examples", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return {a: np.stack(c) for a, c in counts.items()}, n


def table(counts: dict[int, np.ndarray], n: int, args: argparse.Namespace) -> str:
    boot = bootstrap_ap({str(a): c for a, c in counts.items()})
    lines = [f"`{args.model}` on {n} {args.split} examples of `{args.data}` ({args.points} points per frame), the "
             "window expressed in the frame of the camera `age` frames before the newest (0: the paper's Eq. 5)",
             "", "| keyframe age | AP | AP / age 0 (paired 95 %) |", "|---|---|---|"]
    base = pooled_ap(counts[0]) if 0 in counts else float("nan")
    for a, c in counts.items():
        ap = pooled_ap(c)
        lo, hi = boot["ratio_ci95"].get(f"{a}/0", [float("nan")] * 2)
        ratio = "1" if a == 0 else f"{ap / base:.3f} ({lo:.3f}–{hi:.3f})"
        lines.append(f"| {a} | {ap:.4f} | {ratio} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--model", default="tsgrasp-4")
    ap.add_argument("--ages", default="0,1,2,3", help="comma-separated keyframe ages, 0..3 (a window's frames)")
    ap.add_argument("--points", type=int, default=12000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, help="also write the table here (markdown)")
    args = ap.parse_args()
    args.ages = [int(a) for a in args.ages.split(",")]
    if any(a < 0 or a > 3 for a in args.ages) or 0 not in args.ages:
        ap.error(f"--ages: expected ages in 0..3 including 0, got {args.ages}")
    torch.set_num_threads(args.threads)
    text = table(*measure(args), args)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(args.out) as tmp:
            tmp.write_text(text)


if __name__ == "__main__":
    main()
