"""How much one other CPU-bound process slows *one-thread* work on this machine, and whether pinning helps.

Issue 14 asks that each model's per-frame median with one competing CPU-bound process stay within 1.5x of
its idle median. ``benchmarks/stream.py`` (section 2) finds the detector's default falling back to one thread
under load, as intended, yet its one-thread pushes ~1.3-1.5x slower than the same one-thread pushes on the
idle machine. On a machine with two independent cores one thread beside one busy loop should lose nothing;
this probe asks where the loss comes from by timing the same fixed one-thread work, in this process:

- ``matmul``: ``(45000, 64) @ (64, 64)`` fp32, the engine's dense product (compute-bound, fits in L2);
- ``gather+scatter``: ``index_select`` of 45 000 rows of 32 channels and ``index_add_`` back, the engine's
  memory-bound half;
- ``push``: one ``GraspDetector.push`` of the shipped TSGrasp-1 at one thread (the whole pipeline), as shipped
  (numpy's BLAS pool capped at the detector's thread count, ``tsgrasp.threads.blas_limited``) and with that cap
  switched off (numpy's OpenBLAS then keeps one thread per core whatever torch's count).

each idle, then beside one ``while True: pass`` process (the issue's competitor, which touches almost no
memory), unpinned and with this process and the competitor pinned to different CPUs. If even pinned
compute-bound work slows beside a loop that shares no memory with it, the two CPUs share execution hardware
(SMT siblings or an oversubscribed host) and no thread policy can reach the target for work that a second
thread speeds up by less than the loss. The competitor's own loop rate, alone and beside the probe, shows
the same from its side.

    python benchmarks/contention.py [--reps 15]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import time
from unittest import mock

import numpy as np
import torch

from tsgrasp import threads
from tsgrasp.model.pretrained import load_pretrained
from tsgrasp.stream import DetectorConfig, GraspDetector
from tsgrasp.stream.run import DemoSceneConfig, demo_recording

LOOP = ("import sys, time\nn, t0 = 0, time.perf_counter()\nwhile True:\n    n += 1\n"
        "    if n % 2000000 == 0:\n        t = time.perf_counter(); print(2000000 / (t - t0), flush=True); t0 = t\n")
"""The competitor: a busy loop that reports its own rate (iterations per second) every 2 M iterations."""


def kernels() -> dict:
    """The fixed one-thread pieces of work, each a zero-argument callable."""
    g = torch.Generator().manual_seed(0)
    a, w = torch.randn(45000, 64, generator=g), torch.randn(64, 64, generator=g)
    feats = torch.randn(45000, 32, generator=g)
    idx = torch.randint(0, 45000, (45000,), generator=g)
    out = torch.zeros_like(feats)
    rec, _ = demo_recording(DemoSceneConfig(frames=2))
    frame = next(iter(rec.frames()))
    det = GraspDetector(load_pretrained("tsgrasp-1"), DetectorConfig(max_points_per_frame=45000, threads=1))

    def matmul():
        for _ in range(20):
            a @ w

    def gather_scatter():
        for _ in range(20):
            out.zero_().index_add_(0, idx, feats.index_select(0, idx))

    def push():
        det.reset()
        det.push(*frame)

    def push_uncapped():
        with mock.patch.object(threads, "blas_limited", lambda n: contextlib.nullcontext()):
            push()

    return {"matmul": matmul, "gather+scatter": gather_scatter, "push": push, "push, BLAS pool uncapped": push_uncapped}


def median_ms(fn, reps: int) -> float:
    fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def start_competitor(cpu: int | None) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-u", "-c", LOOP], stdout=subprocess.PIPE, text=True)
    if cpu is not None:
        os.sched_setaffinity(proc.pid, {cpu})
    return proc


def loop_rate(proc: subprocess.Popen, reports: int = 3) -> float:
    """The competitor's median iterations per second over its next few reports (its first is discarded)."""
    proc.stdout.readline()
    return float(np.median([float(proc.stdout.readline()) for _ in range(reports)]))


def stop(proc: subprocess.Popen) -> None:
    proc.kill()
    proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=15)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        sys.exit(f"contention: needs at least 2 usable CPUs, this process may run on {len(cpus)}")
    load1 = os.getloadavg()[0]
    print(f"torch {torch.__version__}, CPUs {cpus}, load average {load1:.2f} at start, 1 thread, median of "
          f"{args.reps}\n")
    work = kernels()
    idle = {k: median_ms(fn, args.reps) for k, fn in work.items()}
    rows = {}
    for label, pin in (("unpinned", None), ("pinned apart", (cpus[0], cpus[1]))):
        if pin is not None:
            os.sched_setaffinity(0, {pin[0]})
        proc = start_competitor(None if pin is None else pin[1])
        try:
            loop_rate(proc)  # let it reach the scheduler's steady state
            rows[label] = {k: median_ms(fn, args.reps) for k, fn in work.items()}
            rows[label]["loop"] = loop_rate(proc)
        finally:
            stop(proc)
            os.sched_setaffinity(0, set(cpus))
    proc = start_competitor(cpus[1])
    try:
        alone = loop_rate(proc)
    finally:
        stop(proc)
    print("| work | idle ms | beside the loop, unpinned | ratio | pinned apart | ratio |\n|---|---|---|---|---|---|")
    for k, ms in idle.items():
        u, p = rows["unpinned"][k], rows["pinned apart"][k]
        print(f"| {k} | {ms:.1f} | {u:.1f} | {u / ms:.2f} | {p:.1f} | {p / ms:.2f} |")
    print(f"\nThe competitor's loop: {alone / 1e6:.1f} M it/s alone on CPU {cpus[1]}, "
          f"{rows['unpinned']['loop'] / 1e6:.1f} M it/s beside the probe unpinned "
          f"({rows['unpinned']['loop'] / alone:.2f}), {rows['pinned apart']['loop'] / 1e6:.1f} M it/s pinned apart "
          f"({rows['pinned apart']['loop'] / alone:.2f}).")


if __name__ == "__main__":
    main()
