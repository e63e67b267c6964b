"""Compute and cache the convex parts (`tsgrasp.sim.parts`) of every object of a data set ahead of a physics
evaluation, so the first `tsgrasp evaluate --physics` on a new test set does not spend its first hour in
CoACD. Objects already cached are skipped, so an interrupted run resumes; each parts file is written
atomically.

    python scripts/decompose_objects.py DATA_DIR [DATA_DIR ...] [--workers N]

``--workers N`` (default: the CPU count) decomposes N objects at a time, each CoACD child process at one
OpenMP thread, so N workers keep N cores busy on N objects.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from rich.progress import Progress

from tsgrasp.data.library import load_library_object
from tsgrasp.sim.parts import object_parts, parts_path


def decompose_one(h5: Path) -> int:
    """Parts of one library object, computed and cached (or read from the cache)."""
    return len(object_parts(h5, load_library_object(h5).mesh))


def decompose_all(files: list[Path], workers: int, progress: Progress | None = None) -> int:
    """Decompose ``files`` not cached yet, ``workers`` at a time; returns the number of parts made.

    Threads suffice: CoACD runs in a child process per object (``sim.parts.run_coacd_isolated``), which
    inherits OMP_NUM_THREADS = 1 here when several run at once."""
    todo = [f for f in files if not parts_path(f).exists()]
    task = progress.add_task(f"{len(todo)} of {len(files)} objects", total=len(todo)) if progress else None
    env_before = os.environ.get("OMP_NUM_THREADS")
    if workers > 1:
        os.environ["OMP_NUM_THREADS"] = "1"
    try:
        total = 0
        with ThreadPoolExecutor(max(1, min(workers, len(todo)))) as pool:
            for fut in as_completed([pool.submit(decompose_one, h5) for h5 in todo]):
                total += fut.result()
                if progress:
                    progress.advance(task)
        return total
    finally:
        if env_before is None:
            os.environ.pop("OMP_NUM_THREADS", None)
        else:
            os.environ["OMP_NUM_THREADS"] = env_before


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path, nargs="+", help="data set directories (with objects/*.h5)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="objects decomposed at a time")
    args = ap.parse_args()
    if args.workers < 1:
        raise SystemExit(f"--workers: expected >= 1, got {args.workers}")
    for root in args.data:
        files = sorted((root / "objects").glob("*.h5"))
        if not files:
            raise SystemExit(f"{root}: expected library objects in {root / 'objects'}/*.h5, found none")
        cached = sum(parts_path(f).exists() for f in files)
        t0 = time.perf_counter()
        with Progress() as progress:
            n_parts = decompose_all(files, args.workers, progress)
        print(f"{root}: {len(files) - cached} decomposed ({n_parts} parts) in {(time.perf_counter() - t0) / 60:.1f} "
              f"min with {args.workers} worker(s), {cached} were cached")


if __name__ == "__main__":
    main()
