"""Keep freed large blocks in the process heap, so that a repeated computation does not page-fault each time.

Why: glibc's ``malloc`` serves blocks above its mmap threshold (128 kB, adapting up to 32 MB) with a fresh
``mmap`` and returns them to the kernel on ``free``. A streaming push allocates the same activations every
frame (a 45 000-point, 256-channel feature matrix is 46 MB), and every such allocation is paid again as one
page fault per 4 kB page when it is first written: an out-of-place ReLU of that matrix took 36 ms with the
default heap and 5 ms after :func:`retain_freed_memory`, measured on the 2-core benchmark VM. Per streamed
frame (1 thread, same machine, loaded by other processes, 2 runs each): Contact-GraspNet 386 / 369 ms →
299 / 294 ms, TSGrasp-1 305 / 325 → 302 / 302 ms (its sparse convolutions already reuse scratch buffers,
``sparse/scratch.py``).

The price is memory: the heap keeps its peak size instead of shrinking after each push, which is what a
control loop that repeats the same push wants. The setting is per process (``mallopt``), so it is applied
by the entry points that own the process's loop (``GraspDetector`` unless told otherwise, the ``tsgrasp``
command), never as a side effect of importing the library. Where the C library is not glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

log = logging.getLogger(__name__)

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
RETAIN_BYTES = 1 << 30
"""Blocks up to this size come from the heap, and up to this much free memory at its top stays mapped. (glibc
caps the mmap threshold at ``HEAP_MAX`` / 2 = 32 MB on 64-bit unless it is set explicitly, as here.)"""
_applied: bool | None = None


def _mallopt():
    """glibc's ``mallopt``, or None where the C library has none."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        fn = libc.mallopt
    except (OSError, AttributeError):
        return None
    fn.argtypes, fn.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return fn


def retain_freed_memory() -> bool:
    """Make ``malloc`` keep freed blocks up to :data:`RETAIN_BYTES` for reuse (once per process; idempotent).

    Returns whether the setting is in effect (False where the C library does not support it)."""
    global _applied
    if _applied is None:
        mallopt = _mallopt()
        ok = mallopt is not None and bool(mallopt(M_MMAP_THRESHOLD, RETAIN_BYTES))
        ok = ok and bool(mallopt(M_TRIM_THRESHOLD, RETAIN_BYTES))
        _applied = ok
        log.debug("heap: retain freed blocks up to %d MB: %s", RETAIN_BYTES >> 20, "on" if ok else "unsupported")
    return _applied
