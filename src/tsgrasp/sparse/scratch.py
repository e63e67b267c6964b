"""Per-thread scratch buffers reused by every convolution call on CPU.

Fresh multi-megabyte tensors come from ``mmap`` and are paid again in page faults on every touch: a cold 3^4
convolution of the benchmark scene took 37 000 minor faults and ~25% of its time.
"""

from __future__ import annotations

import threading

from torch import Tensor

SCRATCH_MAX_ELEMS = 1 << 24
"""Largest buffer (elements, 64 MB of float32) :func:`scratch` keeps per slot; larger requests are allocated."""
_scratch = threading.local()


def scratch(slot: str, rows: int, cols: int, like: Tensor) -> Tensor:
    """An uninitialised ``(rows, cols)`` tensor of ``like``'s dtype, on CPU a view of a buffer kept per thread.

    The caller must be done with the view before the next request for the same slot on this thread.
    """
    n = rows * cols
    if like.device.type != "cpu" or n > SCRATCH_MAX_ELEMS:
        return like.new_empty((rows, cols))
    buffers = _scratch.__dict__.setdefault("buffers", {})
    buf = buffers.get((slot, like.dtype))
    if buf is None or buf.numel() < n:
        buf = buffers[(slot, like.dtype)] = like.new_empty(max(n, 1 << 16))
    return buf[:n].view(rows, cols)


def release_scratch() -> None:
    """Free this thread's convolution buffers."""
    _scratch.__dict__.pop("buffers", None)
