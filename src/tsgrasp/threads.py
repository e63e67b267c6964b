"""How many intra-op threads a latency-bound caller should use when other processes share the CPU.

Why (profiled on the 2-core benchmark VM, torch's bundled GNU OpenMP, shipped TSGrasp-4 streaming, with
other CPU-bound processes running): 4.96 s per frame with 2 threads vs 0.74 s with 1. A push runs thousands
of small parallel regions (~4 300 matrix products and as many gathers per frame); at the end of each, a
thread spins (``GOMP_SPINCOUNT``, 300 000 turns by default) waiting for a peer that the scheduler has
preempted in favour of another process, so a region can cost a whole scheduler time slice, and the spinning
steals the CPU the preempted peer needs. ``OMP_WAIT_POLICY=passive`` (1.28 s) or ``GOMP_SPINCOUNT=1000``
(1.03 s) confirm the cause, but they only act when set before torch loads, and one thread is faster still.

So :class:`ThreadPolicy` sizes the thread count to the cores the *other* processes leave free: the CPU time
the whole machine spent (``/proc/stat``) minus this process's own (``time.process_time``), over the time
since the last check, re-checked at most every :data:`RECHECK_S`; the first estimate, before any interval
exists, counts the runnable threads of ``/proc/loadavg``. Where neither file exists (not Linux) it keeps
the caller's thread count. CPU time of this process's other threads counts as free: they are the caller's.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path

import torch
from threadpoolctl import ThreadpoolController

log = logging.getLogger(__name__)

RECHECK_S = 0.5
"""Shortest interval between two load measurements (``/proc/stat`` counts in 10 ms ticks)."""
SLACK = 0.25
"""Cores counted free although that busy: ``threads = floor(free + SLACK)``. An idle machine's background
work (~0.1 core) must not cost a thread, but a core another process uses half the time must: an
oversubscribed thread costs far more than a missing one (module docstring)."""
BLAS_THREADS = 1
"""numpy's BLAS pool inside :meth:`ThreadPolicy.applied`, whatever torch's count (:func:`blas_limited`)."""
PROC_STAT = Path("/proc/stat")
PROC_LOADAVG = Path("/proc/loadavg")


def usable_cores() -> int:
    """Cores this process may run on: its affinity mask, capped by a cgroup-v2 CPU quota when there is one."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        quota, period = Path("/sys/fs/cgroup/cpu.max").read_text().split()[:2]
        if quota != "max":
            cores = min(cores, max(1, math.ceil(int(quota) / int(period))))
    except (OSError, ValueError):
        pass
    return cores


def machine_cpu_seconds(path: Path = PROC_STAT) -> float | None:
    """CPU seconds all processes have run (every CPU, user + system + interrupts + steal), or None."""
    try:
        first = path.read_text().split("\n", 1)[0].split()
    except OSError:
        return None
    if not first or first[0] != "cpu" or len(first) < 8:
        return None
    user, nice, system, _idle, _iowait, irq, softirq, *rest = (int(v) for v in first[1:])
    steal = rest[0] if rest else 0
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def runnable_others(path: Path = PROC_LOADAVG) -> int | None:
    """Threads running or ready to run right now, less the one reading this (``/proc/loadavg``), or None."""
    try:
        running = path.read_text().split()[3].split("/")[0]
    except (OSError, IndexError):
        return None
    return max(0, int(running) - 1)


def threads_for(free_cores: float, cap: int) -> int:
    """The thread count for ``free_cores`` idle cores, between 1 and ``cap``."""
    return max(1, min(cap, math.floor(free_cores + SLACK)))


class ThreadPolicy:
    """``threads``: a fixed count, or ``"auto"`` (module docstring). Use :meth:`applied` around the work."""

    def __init__(self, threads: int | str = "auto") -> None:
        if threads != "auto" and not (isinstance(threads, int) and not isinstance(threads, bool) and threads >= 1):
            raise ValueError(f"threads: expected a positive int or 'auto', got {threads!r}")
        self.threads = threads
        self.cores = usable_cores()
        self._last: tuple[float, float, float] | None = None  # (wall, machine CPU s, own CPU s)
        self._others: float | None = None
        self.chosen: int | None = None
        """The count :meth:`applied` used last."""

    def sample(self) -> tuple[float, float, float] | None:
        busy = machine_cpu_seconds()
        return None if busy is None else (time.perf_counter(), busy, time.process_time())

    def others_busy(self) -> float | None:
        """Cores the other processes kept busy since the last measurement (None: unknown)."""
        now = self.sample()
        if now is None:
            return None
        if self._last is None or now[0] - self._last[0] < RECHECK_S:
            if self._last is None:
                self._last = now
            if self._others is None:  # nothing measured yet: count what is runnable right now
                runnable = runnable_others()
                self._others = None if runnable is None else float(runnable)
            return self._others
        wall, busy, own = (a - b for a, b in zip(now, self._last, strict=True))
        self._last = now
        self._others = max(0.0, busy - own) / wall
        return self._others

    def choose(self, cap: int) -> int:
        """Threads for the next piece of work, at most ``cap`` (the caller's own setting)."""
        if self.threads != "auto":
            return int(self.threads)
        others = self.others_busy()
        if others is None:
            return cap
        return threads_for(self.cores - others, cap)

    @contextlib.contextmanager
    def applied(self) -> Iterator[int]:
        """Run the body with :meth:`choose` threads, restoring the counts after: torch's
        (``torch.set_num_threads``) and numpy's BLAS pool, capped at :data:`BLAS_THREADS` (:func:`blas_limited`)."""
        before = torch.get_num_threads()
        n = self.choose(before)
        if n != self.chosen:
            log.debug("threads: %d of %d (others busy: %s cores)", n, before, self._others)
        self.chosen = n
        with blas_limited(min(n, BLAS_THREADS)):
            if n == before:
                yield n
                return
            torch.set_num_threads(n)
            try:
                yield n
            finally:
                torch.set_num_threads(before)


@functools.cache
def blas_controller() -> ThreadpoolController:
    """The thread pools of the BLAS libraries loaded when first asked (numpy's OpenBLAS: loaded on import)."""
    return ThreadpoolController().select(user_api="blas")


def blas_limited(n: int) -> contextlib.AbstractContextManager:
    """Cap numpy's BLAS pool at ``n`` threads for a block. Why: torch's count does not reach it, and numpy's
    OpenBLAS keeps one thread per core, whose workers spin for a while after every product; a push's few small
    float64 products (grasp selection) then leave spinning threads behind that take a core from torch's next
    parallel regions. Beside a competing process (``benchmarks/contention.py``, 2-core AMD EPYC) a one-thread
    TSGrasp-1 push took 1.10x / 1.23x its idle time, unpinned / pinned apart, with the pool at 2 threads, and
    1.00x / 1.04x capped. On the idle machine a pool of 2 beside torch's 2 threads cost a TSGrasp-1 push 286-352
    ms against 214-226 ms with the pool at 1 (``benchmarks/stream.py`` section 8, two runs, 2026-12-22), so
    :meth:`ThreadPolicy.applied` caps it at :data:`BLAS_THREADS` = 1 whatever torch's count: those products
    are too small to share out. Costs ~30 us per block."""
    pools = blas_controller()
    if all(p["num_threads"] <= n for p in pools.info()):
        return contextlib.nullcontext()
    return pools.limit(limits=n)
