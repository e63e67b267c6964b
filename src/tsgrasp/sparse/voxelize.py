"""Voxelization of stamped points (paper Eq. 6) and slicing voxel outputs back to the points.

Voxel ``floor(p / s)`` per axis: ``floor``, not truncation toward zero (the original's ``int()`` cast merged
``(-s, s)`` into one doubled voxel at 0). Rows are ``[batch, x, y, z, t]`` with ``t`` the frame index
(``[batch, x, y, z]`` without frames), unique, in parity-major order (:mod:`tsgrasp.sparse.kmap`); the feature
is the point count.
"""

from __future__ import annotations

import logging

import torch
from torch import Tensor

from .kmap import unique_rows
from .tensor import SparseTensor

log = logging.getLogger(__name__)


def _check_index(v: Tensor | None, m: int, name: str) -> None:
    if v is None:
        return
    if v.shape != (m,) or v.is_floating_point() or v.dtype == torch.bool:
        raise ValueError(f"{name}: expected an integer tensor of shape ({m},), got {v.dtype} {tuple(v.shape)}")


def voxelize(
    points: Tensor, batch: Tensor | None = None, frame: Tensor | None = None, voxel_size: float = 0.005
) -> SparseTensor:
    """Voxels of ``points (M, 3)`` (metres) with optional ``batch (M,)`` and ``frame (M,)`` indices.

    Returns a stride-1 :class:`SparseTensor` with one row per occupied voxel, ``feats (N, 1)`` = number of
    points in it (``points.dtype``), D = 4 when ``frame`` is given else 3. Its cache remembers the point →
    voxel index, so :func:`tsgrasp.sparse.slice` maps any tensor on these coordinates back to the points.
    """
    if points.ndim != 2 or points.shape[1] != 3 or not points.is_floating_point():
        got = f"{points.dtype} {tuple(points.shape)}"
        raise ValueError(f"points: expected a floating tensor of shape (M, 3), got {got}")
    if not voxel_size > 0:
        raise ValueError(f"voxel_size: expected > 0, got {voxel_size}")
    m = points.shape[0]
    _check_index(batch, m, "batch")
    _check_index(frame, m, "frame")
    if batch is None:
        batch = torch.zeros(m, dtype=torch.long, device=points.device)
    if m and int(batch.min()) < 0:
        raise ValueError("batch: expected non-negative indices")
    if m and not bool(torch.isfinite(points).all()):
        raise ValueError("points: expected finite coordinates")
    cols = [batch.long()[:, None], torch.floor(points / voxel_size).long()]
    if frame is not None:
        cols.append(frame.long()[:, None])
    coords = torch.cat(cols, 1)
    unique, inverse = unique_rows(coords)
    counts = torch.bincount(inverse, minlength=unique.shape[0])
    x = SparseTensor(unique, counts.to(points.dtype)[:, None])
    x.cache.point_index = inverse
    return x


def slice(x: SparseTensor, inverse: Tensor | None = None) -> Tensor:
    """Per-point features ``(M, C)``: row ``inverse[i]`` of ``x.feats`` for every point ``i``.

    ``inverse`` defaults to the point → voxel index recorded by :func:`voxelize` for ``x``'s coordinates.
    """
    if inverse is None:
        inverse = x.cache.point_index
        if inverse is None:
            raise ValueError("slice: x's coordinates did not come from voxelize(); pass the inverse index")
    return x.feats.index_select(0, inverse)
