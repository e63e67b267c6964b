"""The depth frames of a few stored trajectories seen through a sensor model, one row per trajectory, oldest frame
left: a look at what a sensor model hides or corrupts before trusting numbers measured through it.

    python scripts/sensor_preview.py --data DIR --sensor wrist-fingers --out preview.png [--rows 2] [--kind wrist]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import h5py
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from tsgrasp.atomic import atomic_path  # noqa: E402
from tsgrasp.data.sensors import SENSORS  # noqa: E402
from tsgrasp.data.shards import read_trajectory  # noqa: E402


def trajectories(root: Path, kind: str | None):
    """``(shard, scene key, trajectory key)`` of the stored trajectories, of ``kind`` if given, in file order."""
    for path in sorted((root / "shards").glob("*.h5")):
        with h5py.File(path, "r") as f:
            for scene in f:
                for traj in (k for k in f[scene] if k.startswith("traj_")):
                    if kind is None or f[scene][traj].attrs.get("trajectory", "orbit") == kind:
                        yield path, scene, traj


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="a generated data set directory")
    ap.add_argument("--sensor", required=True, choices=sorted(SENSORS))
    ap.add_argument("--out", type=Path, required=True, help="PNG to write")
    ap.add_argument("--rows", type=int, default=2, help="trajectories to show")
    ap.add_argument("--kind", default=None, choices=["orbit", "wrist"], help="only trajectories of this kind")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sensor's noise")
    args = ap.parse_args()
    sensor, rng = SENSORS[args.sensor](), np.random.default_rng(args.seed)
    picked = [t for _, t in zip(range(args.rows), trajectories(args.data, args.kind), strict=False)]
    if not picked:
        raise SystemExit(f"{args.data}: no stored trajectories{f' of kind {args.kind}' if args.kind else ''}")
    rows = []
    for path, scene, traj in picked:
        with h5py.File(path, "r") as f:
            rows.append((scene, read_trajectory(f, scene, traj, slice(None))["depth"]))
    frames = max(len(d) for _, d in rows)
    fig, axes = plt.subplots(len(rows), frames, figsize=(3 * frames, 3 * len(rows)), squeeze=False)
    for (scene, depth), row in zip(rows, axes, strict=True):
        for i, ax in enumerate(row):
            ax.axis("off")
            if i < len(depth):
                seen = sensor.apply(depth[i], rng)
                ax.imshow(np.where(seen > 0, seen, np.nan), cmap="viridis")
                ax.set_title(f"{scene} frame {i}" + (" (newest)" if i == len(depth) - 1 else ""), fontsize=8)
    fig.suptitle(f"{args.data.name} through {args.sensor} (empty depth white)", fontsize=10)
    fig.tight_layout()
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
