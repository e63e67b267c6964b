"""What an optimizer step does beyond Adam's own rule: the fine-tune warm-up and a larger rate for the time taps
of an inflated 4-D network.

**Time taps.** :func:`~tsgrasp.model.inflate.inflate` starts a 4-D TSGrasp net at its 1-frame parent: every
submanifold kernel holds the 3-D kernel on its centre time tap and zeros on the taps that read another frame
(``t = ±1``). Fine-tuning at the rate that keeps the spatial weights where the 1-frame net left them moves each of
those zeros by at most ~lr per step (Adam's steps are about lr whatever the gradient's size), so 181 steps at
lr 1e-4 left the time taps of the shipped TSGrasp-4 at 1.3–1.9 % of its centre taps' RMS (in the layers at
strides 1 and 2, the only ones with several time slices): the 4-D net was still almost its parent.
:func:`scaled_time_taps` multiplies those taps' update by a factor after each step
(``w ← w_before + scale · (w_after − w_before)``), an exact per-weight learning-rate factor for any optimizer,
where scaling their gradients would not be (Adam divides the scale out). Letting them learn 10× / 30× faster did
not help (``reports/time-taps``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import Tensor, nn

from .. import sparse as sp
from ..sparse.kmap import time_tap_mask


def warmup_factor(step: int, warmup_steps: int) -> float:
    """The learning-rate factor of optimizer step ``step`` (0-based) under a linear warm-up."""
    return 1.0 if step >= warmup_steps else (step + 1) / warmup_steps


@contextlib.contextmanager
def warmed_up(optimizer: torch.optim.Optimizer, step: int, warmup_steps: int) -> Iterator[None]:
    """Scale every group's learning rate by ``(step + 1) / warmup_steps`` while ``step < warmup_steps``,
    restoring the scheduled rate after, so the per-epoch scheduler keeps its own state (and a resumed run,
    which restores ``step``, takes the same rate)."""
    factor = warmup_factor(step, warmup_steps)
    if factor == 1.0:
        yield
        return
    scheduled = [g["lr"] for g in optimizer.param_groups]
    for g, lr in zip(optimizer.param_groups, scheduled, strict=True):
        g["lr"] = lr * factor
    try:
        yield
    finally:
        for g, lr in zip(optimizer.param_groups, scheduled, strict=True):
            g["lr"] = lr


def time_taps(net: nn.Module) -> list[tuple[nn.Parameter, Tensor]]:
    """``(weight, offsets)`` of every 4-D submanifold convolution in ``net``: the kernel offsets (rows of its
    ``(K, C_in, C_out)`` weight) that read another frame (time offset ≠ 0). Empty for 3-D networks and
    kernels without time taps (``UNetConfig.time_taps``)."""
    taps = []
    for m in net.modules():
        if (isinstance(m, sp.Conv) and m.D == 4 and m.stride == 1 and m.kernel_size % 2 == 1 and m.kernel_size > 1
                and m.time_taps):  # a kernel without time taps never reads them
            taps.append((m.weight, time_tap_mask(m.kernel_size).nonzero()[:, 0].to(m.weight.device)))
    return taps


@contextlib.contextmanager
def scaled_time_taps(taps: list[tuple[nn.Parameter, Tensor]], scale: float) -> Iterator[None]:
    """Around an optimizer step: multiply the update of every time tap in ``taps`` (:func:`time_taps`) by
    ``scale``; other weights take the optimizer's update unchanged."""
    if scale == 1.0 or not taps:
        yield
        return
    before = [w.detach().index_select(0, rows) for w, rows in taps]
    yield
    with torch.no_grad():
        for (w, rows), old in zip(taps, before, strict=True):
            new = w.index_select(0, rows)
            w.index_copy_(0, rows, old + scale * (new - old))
