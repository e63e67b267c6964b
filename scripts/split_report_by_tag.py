"""AP of a `tsgrasp evaluate` report's methods on the frames of each kind (trajectory: orbit / wrist; scene
type: table / bin / pile), with paired 95 % intervals of the ratios, from the report's per-frame counts and the
tags of the test examples it scored (the report's frame i is the data set's test example i).

    python scripts/split_report_by_tag.py --report REPORT --data DIR [--tag trajectory] [--pairs a:b,...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tsgrasp.data.dataset import DatasetConfig, GraspDataset
from tsgrasp.eval.metrics import bootstrap_ap, pooled_ap
from tsgrasp.eval.report import read_frame_counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", type=Path, required=True, help="a tsgrasp evaluate report directory")
    ap.add_argument("--data", type=Path, required=True, help="the data set it evaluated (--data)")
    ap.add_argument("--tag", default="trajectory", choices=["trajectory", "scene_type"])
    ap.add_argument("--pairs", default="", help="ratios to print, first:second,... (default: every pair)")
    args = ap.parse_args()
    counts = read_frame_counts(args.report)
    n = len(next(iter(counts.values())))
    # the examples evaluate scored: 4-frame windows (frames=1 would list every frame of a trajectory)
    tags = GraspDataset(args.data, "test", DatasetConfig(frames=4)).tags
    if len(tags) < n:
        raise SystemExit(f"{args.report} scored {n} frames but {args.data} has {len(tags)} test examples")
    kinds = np.array([t.get(args.tag, "?") for t in tags[:n]])
    names = list(counts)
    pairs = [p.split(":") for p in args.pairs.split(",") if p] or [
        (a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    print(f"| {args.tag} | frames | " + " | ".join(f"AP {m}" for m in names) + " | "
          + " | ".join(f"{a} / {b} (95 %)" for a, b in pairs) + " |")
    print("|---|---|" + "---|" * (len(names) + len(pairs)))
    for kind in [*sorted(set(kinds)), "all"]:
        rows = np.ones(n, bool) if kind == "all" else kinds == kind
        sub = {m: c[rows] for m, c in counts.items()}
        boot = bootstrap_ap(sub)
        ratios = []
        for a, b in pairs:
            lo, hi = boot["ratio_ci95"][f"{a}/{b}"]
            ratios.append(f"{pooled_ap(sub[a]) / pooled_ap(sub[b]):.3f} ({lo:.3f}–{hi:.3f})")
        print(f"| {kind} | {int(rows.sum())} | " + " | ".join(f"{pooled_ap(sub[m]):.3f}" for m in names) + " | "
              + " | ".join(ratios) + " |")


if __name__ == "__main__":
    main()
