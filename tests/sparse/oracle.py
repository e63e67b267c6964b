"""Dense reference convolutions for the sparse engine, written without its kernel-map code.

Each oracle scatters the sparse input into a zero-padded dense grid ``(B, *S, C)`` and sums, over the kernel
offsets, the dense grid shifted by the offset times that offset's weight; the result is read at the output
sites. Conventions (the engine documents the same): offsets in lexicographic order, first axis slowest; odd
kernels centred, even kernels ``0 .. k-1``; a strided output site ``o`` reads ``stride·o + d``.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch
from torch import Tensor


def offsets(kernel_size: int, D: int) -> list[tuple[int, ...]]:
    start = -(kernel_size // 2) if kernel_size % 2 else 0
    return list(itertools.product(range(start, start + kernel_size), repeat=D))


def strided_sites(coords: Tensor, stride: int) -> Tensor:
    """``unique(floor(c / stride))`` rows, sorted lexicographically (numpy, independent of the engine)."""
    c = coords.numpy().copy()
    c[:, 1:] = np.floor_divide(c[:, 1:], stride)
    return torch.from_numpy(np.unique(c, axis=0)).reshape(-1, coords.shape[1])


def _grid(coords: Tensor, pad: int) -> tuple[Tensor, tuple[int, ...], int]:
    lo = coords[:, 1:].amin(0) - pad
    shape = tuple((coords[:, 1:].amax(0) - lo + 1 + pad).tolist())
    return lo, shape, int(coords[:, 0].max()) + 1


def _index(coords: Tensor, lo: Tensor) -> tuple[Tensor, ...]:
    return (coords[:, 0], *(coords[:, 1:] - lo).unbind(1))


def submanifold(coords: Tensor, feats: Tensor, weight: Tensor, kernel_size: int) -> Tensor:
    """Output features on ``coords`` of a stride-1 convolution: ``Σ_d X[c + d] @ W[d]``."""
    if len(coords) == 0:
        return feats.new_zeros((0, weight.shape[2]))
    D = coords.shape[1] - 1
    lo, shape, B = _grid(coords, kernel_size // 2 if kernel_size % 2 else kernel_size - 1)  # pad >= |d|: no wrap
    X = feats.new_zeros((B, *shape, feats.shape[1]))
    X[_index(coords, lo)] = feats
    Y = feats.new_zeros((B, *shape, weight.shape[2]))
    for j, d in enumerate(offsets(kernel_size, D)):
        shifted = torch.roll(X, shifts=[-v for v in d], dims=list(range(1, D + 1)))  # shifted[p] = X[p + d]
        Y += shifted @ weight[j]
    return Y[_index(coords, lo)]


def strided(coords: Tensor, feats: Tensor, weight: Tensor, kernel_size: int, stride: int) -> tuple[Tensor, Tensor]:
    """Output sites ``unique(floor(c / s))`` (sorted) and features ``Σ_d X[s·o + d] @ W[d]``."""
    out = strided_sites(coords, stride)
    if len(coords) == 0:
        return out, feats.new_zeros((0, weight.shape[2]))
    D = coords.shape[1] - 1
    pad = kernel_size + stride
    lo, shape, B = _grid(coords, pad)
    X = feats.new_zeros((B, *shape, feats.shape[1]))
    X[_index(coords, lo)] = feats
    y = feats.new_zeros((len(out), weight.shape[2]))
    for j, d in enumerate(offsets(kernel_size, D)):
        src = out.clone()
        src[:, 1:] = stride * src[:, 1:] + torch.tensor(d)
        y += X[_index(src, lo)] @ weight[j]
    return out, y


def transposed(coords: Tensor, feats: Tensor, weight: Tensor, kernel_size: int, stride: int, target: Tensor) -> Tensor:
    """Features on the fine ``target`` sites: coarse site ``o`` adds ``x[o] @ W[d]`` at ``s·o + d``."""
    if len(target) == 0 or len(coords) == 0:
        return feats.new_zeros((len(target), weight.shape[2]))
    D = coords.shape[1] - 1
    every = torch.cat([target, coords * torch.tensor([1] + [stride] * D)])
    lo, shape, B = _grid(every, kernel_size + stride)
    B = max(B, int(coords[:, 0].max()) + 1)
    Y = feats.new_zeros((B, *shape, weight.shape[2]))
    for j, d in enumerate(offsets(kernel_size, D)):
        dst = coords.clone()
        dst[:, 1:] = stride * dst[:, 1:] + torch.tensor(d)
        Y.index_put_(_index(dst, lo), feats @ weight[j], accumulate=True)
    return Y[_index(target, lo)]
