"""Compute and cache the convex parts (`tsgrasp.sim.parts`) of every object of a data set ahead of a physics
evaluation, so the first `tsgrasp evaluate --physics` on a new test set does not spend its first hour in
CoACD. Objects already cached are skipped, so an interrupted run resumes; each parts file is written
atomically.

    OMP_NUM_THREADS=1 python scripts/decompose_objects.py DATA_DIR [DATA_DIR ...]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rich.progress import track

from tsgrasp.data.library import load_library_object
from tsgrasp.sim.parts import object_parts, parts_path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path, nargs="+", help="data set directories (with objects/*.h5)")
    args = ap.parse_args()
    for root in args.data:
        files = sorted((root / "objects").glob("*.h5"))
        if not files:
            raise SystemExit(f"{root}: expected library objects in {root / 'objects'}/*.h5, found none")
        todo = [f for f in files if not parts_path(f).exists()]
        t0, counts = time.perf_counter(), []
        for h5 in track(todo, description=f"{root.name}: {len(todo)} of {len(files)} objects"):
            counts.append(len(object_parts(h5, load_library_object(h5).mesh)))
        print(f"{root}: {len(todo)} decomposed ({sum(counts)} parts) in {(time.perf_counter() - t0) / 60:.1f} min, "
              f"{len(files) - len(todo)} were cached")


if __name__ == "__main__":
    main()
