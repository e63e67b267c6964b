"""Low-precision convolution as one dense product per block of outputs ("implicit GEMM").

For each output row the features of its ``K`` kernel neighbours are gathered side by side into one row of
``K·C_in`` values (a zero row where a neighbour is absent) and multiplied by the weights laid out as
``(K·C_in, C_out)``. The sum over offsets then happens inside the matrix multiply, which accumulates in fp32
even for bf16 operands, so there is no scatter: the offset-by-offset path (:mod:`.conv`) has to add bf16
products with an fp32 CSR product after converting them, and that conversion cost more than bf16 saved.

The price is the absent neighbours: a 3^4 map of the streaming window has ~20 of 81 neighbours per site, so
~3/4 of the gathered values are zeros. With AMX, bf16 products are ~6x cheaper than fp32 ones here
(measured 800 vs 140 GFLOP/s on one core), which more than pays for them: on the streaming window's finest
level, 1 thread, 32 -> 32 channels took 79 ms vs 238 ms for the fp32 offset-by-offset path (same load).
Offsets that no output of a block reaches are left out of that block's product (coarse levels of a 4-frame
window have a single time slice, so two thirds of the 3^4 offsets are empty there).
"""

from __future__ import annotations

import logging

import torch
from torch import Tensor

from .kmap import KernelMap
from .scratch import scratch

log = logging.getLogger(__name__)

BLOCK_ROWS = 1024
"""Output rows per product (the benchmark window's finest level, bf16, 16-64 channels: within 10 % of the best
block size, 256-4096, at every width)."""


class NeighbourTable:
    """``rows (K, n_out)`` int: the input row each output reads through each offset, ``n_in`` where none;
    per block of :data:`BLOCK_ROWS` outputs, the offsets some output of the block reads (None: all).

    Offset-major, so each offset's pairs are written into one contiguous row (an ``(n_out, K)`` layout, what
    the gather wants, took 4x longer to build: every pair became a write ``K`` elements from the previous).
    A block transposes its ``(K, block)`` slice instead.
    """

    def __init__(self, kmap: KernelMap) -> None:
        K, n_in, n_out, b = kmap.volume, kmap.n_in, kmap.n_out, kmap.bounds
        device, dtype = kmap.in_idx.device, kmap.in_idx.dtype
        rows = torch.full((K, n_out), n_in, dtype=dtype, device=device)
        for k in range(K):
            if b[k] < b[k + 1]:
                rows[k][kmap.out_idx[b[k] : b[k + 1]]] = kmap.in_idx[b[k] : b[k + 1]]
        if kmap.identity is not None:  # its pairs are implicit: (i, i) for every row
            rows[kmap.identity] = torch.arange(n_out, dtype=dtype, device=device)
        self.rows, self.n_in, self.volume, self.block = rows, n_in, K, BLOCK_ROWS
        n_blocks = -(-n_out // self.block)
        used = torch.zeros((K, n_blocks), dtype=torch.bool, device=device)
        for k in range(K):
            if b[k] < b[k + 1]:
                used[k][kmap.out_idx[b[k] : b[k + 1]] // self.block] = True
        if kmap.identity is not None:
            used[kmap.identity] = True
        full = used.all(0).tolist()
        self.offsets: list[Tensor | None] = [
            None if f else u.nonzero()[:, 0] for f, u in zip(full, used.t().unbind(0), strict=True)
        ]

    def blocks(self):
        """``(start, stop, offsets or None)`` per block of output rows."""
        n = self.rows.shape[1]
        for j, s in enumerate(range(0, n, self.block)):
            yield s, min(n, s + self.block), self.offsets[j]


def neighbour_table(kmap: KernelMap) -> NeighbourTable:
    """The map's :class:`NeighbourTable`, built once per map."""
    table = getattr(kmap, "_neighbours", None)
    if table is None:
        table = kmap._neighbours = NeighbourTable(kmap)
    return table


def padded(feats: Tensor) -> Tensor:
    """``feats`` with one zero row appended (what absent neighbours read)."""
    out = feats.new_empty((feats.shape[0] + 1, feats.shape[1]))
    out[:-1].copy_(feats)
    out[-1].zero_()
    return out


def gather_block(src: Tensor, table: NeighbourTable, start: int, stop: int, offsets: Tensor | None) -> Tensor:
    """``(stop - start, k·C)`` neighbour features of outputs ``start..stop`` (``k`` = offsets kept)."""
    rows = table.rows[:, start:stop]
    if offsets is not None:
        rows = rows.index_select(0, offsets)
    rows = rows.t().reshape(-1)
    out = scratch("neighbours", rows.shape[0], src.shape[1], src)
    return torch.index_select(src, 0, rows, out=out).view(stop - start, -1)


def block_weight(weight: Tensor, offsets: Tensor | None) -> Tensor:
    """``weight (K, C_in, C_out)`` as ``(k·C_in, C_out)`` for the kept offsets."""
    w = weight if offsets is None else weight.index_select(0, offsets)
    return w.reshape(-1, weight.shape[2])


def implicit_conv(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """``out (n_out, C_out)`` of :func:`~tsgrasp.sparse.conv.apply_kernel_map`, in ``feats``' dtype
    (bf16: each output summed in fp32 inside the product, rounded once)."""
    table = neighbour_table(kmap)
    src = padded(feats)
    out = feats.new_empty((kmap.n_out, weight.shape[2]))
    full = weight.reshape(-1, weight.shape[2])
    for start, stop, offsets in table.blocks():
        w = full if offsets is None else block_weight(weight, offsets)
        torch.mm(gather_block(src, table, start, stop, offsets), w, out=out[start:stop])
    return out


def implicit_weight_grad(feats: Tensor, grad_out: Tensor, kmap: KernelMap) -> Tensor:
    """``grad_W (K, C_in, C_out)`` in fp32: per block, gathered neighbours^T @ ``grad_out`` rows."""
    table = neighbour_table(kmap)
    src = padded(feats)
    K, c_in, c_out = kmap.volume, feats.shape[1], grad_out.shape[1]
    grad = torch.zeros((K, c_in, c_out), dtype=torch.float32, device=feats.device)
    for start, stop, offsets in table.blocks():
        part = (gather_block(src, table, start, stop, offsets).T @ grad_out[start:stop]).float()
        if offsets is None:
            grad += part.view(K, c_in, c_out)
        else:
            grad.index_add_(0, offsets, part.view(-1, c_in, c_out))
    return grad
