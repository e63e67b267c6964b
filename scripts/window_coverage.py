"""How much a 4-frame window shows that its newest frame does not (issue 13, reports/viewpoint).

For held-out examples of one or more data sets, prints per data set:
- the share of the older frames' points farther than ``--radius`` from every point of the newest frame
  (surface the window adds), and
- the share of ground-truth grasp contacts within ``--radius`` of some observed point, seen by the newest
  frame alone and by the whole window (graspable surface the window adds).

    python scripts/window_coverage.py --data data/viewpoint/paper-test data/viewpoint/wide-test [--sensor wrist-fingers]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from tsgrasp.data.dataset import DatasetConfig, GraspDataset
from tsgrasp.data.sensors import SENSORS


def example_coverage(ex: dict, radius: float) -> tuple[float, float, float]:
    """``(new-surface share, contacts seen by the newest frame, contacts seen by the window)``."""
    points = ex["points"].numpy()
    valid = ex["point_valid"].numpy()
    frames = [points[i][valid[i]] for i in range(points.shape[0])]
    newest = cKDTree(frames[-1])
    older = np.concatenate(frames[:-1])
    new_share = float((newest.query(older, distance_upper_bound=radius)[0] > radius).mean())
    contacts = ex["contacts"].numpy().reshape(-1, 3)
    if len(contacts) == 0:  # a scene without a feasible grasp (some piles) has no contacts to see
        return new_share, float("nan"), float("nan")
    window = cKDTree(np.concatenate(frames))
    seen_newest = float((newest.query(contacts, distance_upper_bound=radius)[0] <= radius).mean())
    seen_window = float((window.query(contacts, distance_upper_bound=radius)[0] <= radius).mean())
    return new_share, seen_newest, seen_window


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="generated data set directories")
    parser.add_argument("--examples", type=int, default=100, help="examples per data set (the first ones)")
    parser.add_argument("--radius", type=float, default=0.005, help="metres (the label radius)")
    parser.add_argument("--sensor", default="none", choices=["none", *SENSORS],
                        help="sensor model applied to every frame (as tsgrasp evaluate --sensor)")
    args = parser.parse_args()
    print(f"sensor: {args.sensor}\n")
    print(f"| data | examples | older-frame points > {1e3 * args.radius:.0f} mm from the newest frame "
          "| contacts seen, newest frame | contacts seen, 4-frame window |")
    print("|---|---|---|---|---|")
    for root in args.data:
        ds = GraspDataset(root, split=None, cfg=DatasetConfig(frames=4, sensor=args.sensor))
        n = min(args.examples, len(ds))
        rows = np.array([example_coverage(ds[i], args.radius) for i in range(n)])
        new, seen1, seen4 = np.nanmean(rows, axis=0)
        with_contacts = int(np.isfinite(rows[:, 1]).sum())
        print(f"| {root.name} | {n} ({with_contacts} with contacts) | {new:.3f} | {seen1:.3f} | {seen4:.3f} |")


if __name__ == "__main__":
    main()
