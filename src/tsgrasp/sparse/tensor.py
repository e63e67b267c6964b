"""Sparse tensors: integer coordinates ``(N, 1 + D)`` plus features ``(N, C)`` and a shared coordinate cache.

Coordinate rows are ``[batch, x, y, z]`` (D = 3) or ``[batch, x, y, z, t]`` (D = 4), int64. Coordinates are
stored **in units of the tensor's own level**: a tensor produced by a stride-2 convolution of a stride-1 tensor
holds ``floor(c / 2)`` and has ``stride == 2`` (the tensor stride, in finest-voxel units, the same on every
axis, time included). A row ``c`` at stride ``S`` therefore covers the finest voxels ``S·c .. S·c + S - 1``.

Every tensor carries a :class:`CoordCache` shared by all tensors with the same coordinates (``replace``,
submanifold convolutions, ``BatchNorm`` …): it holds the coordinate index (packed keys, sorted order or dense
table), kernel maps and down-sampled coordinate sets, so each map is built once per level.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

log = logging.getLogger(__name__)


class CoordCache:
    """Everything derived from one coordinate set: index, kernel maps, coarser levels.

    Not part of the public API; tensors with the same coordinates share one instance.
    """

    def __init__(self, coords: Tensor, stride: int) -> None:
        self.coords = coords
        self.stride = stride
        self.index: Any = None
        """Coordinate index (``index.CoordIndex``) built lazily for neighbour look-ups."""
        self.maps: dict[tuple, Any] = {}
        """Kernel maps keyed by ``(type, kernel_size, stride, other cache)``."""
        self.children: dict[int, tuple[CoordCache, Tensor]] = {}
        """Down-sampled coordinate sets: ``stride -> (coarse cache, fine-row -> coarse-row index)``."""
        self.point_index: Tensor | None = None
        """Point -> row index when the coordinates came from :func:`tsgrasp.sparse.voxelize`."""

    @property
    def D(self) -> int:
        return self.coords.shape[1] - 1


@dataclass(frozen=True, eq=False)
class SparseTensor:
    """Features on unique integer sites of a batch of D-dimensional grids.

    ``coords`` int64 ``(N, 1 + D)`` rows ``[batch, x, y, z(, t)]``, ``feats`` floating ``(N, C)``, ``stride``
    the tensor stride (coordinates are in units of it, see the module docstring). Rows must be unique; that
    is checked by :func:`check_unique` (and at voxelization), not by every layer.
    """

    coords: Tensor
    feats: Tensor
    stride: int = 1
    _cache: CoordCache | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_coords(self.coords)
        f = self.feats
        if not isinstance(f, Tensor) or f.ndim != 2 or not f.is_floating_point():
            got = (tuple(f.shape), f.dtype) if isinstance(f, Tensor) else type(f).__name__
            raise ValueError(f"feats: expected a floating tensor of shape (N, C), got {got}")
        if f.shape[0] != self.coords.shape[0]:
            raise ValueError(f"feats: expected {self.coords.shape[0]} rows (one per coordinate), got {f.shape[0]}")
        if f.device != self.coords.device:
            raise ValueError(f"feats: expected device {self.coords.device} (coords), got {f.device}")
        if not isinstance(self.stride, int) or self.stride < 1:
            raise ValueError(f"stride: expected a positive int, got {self.stride!r}")
        cache = self._cache
        if cache is None:
            object.__setattr__(self, "_cache", CoordCache(self.coords, self.stride))
        elif cache.coords is not self.coords or cache.stride != self.stride:
            raise ValueError("_cache: belongs to other coordinates; use SparseTensor.replace to share it")

    @property
    def D(self) -> int:
        """Number of convolved axes (3 or 4)."""
        return self.coords.shape[1] - 1

    @property
    def cache(self) -> CoordCache:
        """The coordinate cache shared with every tensor on these coordinates."""
        assert self._cache is not None
        return self._cache

    @property
    def device(self) -> torch.device:
        return self.feats.device

    def __len__(self) -> int:
        return self.coords.shape[0]

    def replace(self, feats: Tensor) -> SparseTensor:
        """Same coordinates (and cache), new features ``(N, C')``."""
        return SparseTensor(self.coords, feats, self.stride, self._cache)

    def to(self, device: torch.device | str) -> SparseTensor:
        """Copy to ``device``; the copy gets a fresh cache (kernel maps are rebuilt there)."""
        device = torch.device(device)
        if device == self.device:
            return self
        return SparseTensor(self.coords.to(device), self.feats.to(device), self.stride)

    def batch_size(self) -> int:
        """``1 + max(batch index)`` (0 for an empty tensor)."""
        return int(self.coords[:, 0].max()) + 1 if len(self) else 0

    def to_dense(self, shape: tuple[int, ...] | None = None, origin: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Dense ``(B, C, *shape)`` tensor and its ``origin (D,)``: site ``c`` lands at ``c[1:] - origin``.

        Defaults: ``origin`` = per-axis minimum, ``shape`` = the bounding box. Meant for tests and small grids.
        """
        D, C = self.D, self.feats.shape[1]
        if origin is None:
            origin = self.coords[:, 1:].amin(0) if len(self) else torch.zeros(D, dtype=torch.long)
        origin = origin.to(self.coords)
        local = self.coords[:, 1:] - origin
        if shape is None:
            shape = tuple((local.amax(0) + 1).tolist()) if len(self) else (0,) * D
        if len(self) and ((local < 0).any() or (local >= torch.tensor(shape, device=local.device)).any()):
            raise ValueError(f"to_dense: coordinates fall outside the grid of shape {shape} at origin {origin}")
        dense = self.feats.new_zeros((self.batch_size(), *shape, C))
        dense[(self.coords[:, 0], *local.unbind(1))] = self.feats
        return dense.movedim(-1, 1), origin

    @classmethod
    def from_dense(cls, dense: Tensor, origin: Tensor | None = None, stride: int = 1) -> SparseTensor:
        """Sites of ``dense (B, C, *S)`` where any channel is non-zero, with coordinates ``index + origin``."""
        if dense.ndim not in (5, 6):
            raise ValueError(f"dense: expected shape (B, C, X, Y, Z[, T]), got {tuple(dense.shape)}")
        last = dense.movedim(1, -1)
        idx = last.ne(0).any(-1).nonzero()
        coords = idx.clone()
        if origin is not None:
            coords[:, 1:] += origin.to(coords)
        return cls(coords, last[tuple(idx.unbind(1))], stride)


def check_coords(coords: Tensor) -> None:
    """Raise ``ValueError`` unless ``coords`` is an int64 ``(N, 4)`` or ``(N, 5)`` tensor."""
    if not isinstance(coords, Tensor) or coords.ndim != 2 or coords.shape[1] not in (4, 5):
        got = tuple(coords.shape) if isinstance(coords, Tensor) else type(coords).__name__
        raise ValueError(f"coords: expected shape (N, 4) [b, x, y, z] or (N, 5) [b, x, y, z, t], got {got}")
    if coords.dtype != torch.int64:
        raise ValueError(f"coords: expected dtype torch.int64, got {coords.dtype}")


def check_unique(x: SparseTensor) -> None:
    """Raise ``ValueError`` if ``x`` has repeated coordinate rows or negative batch indices (debug helper)."""
    if len(x) == 0:
        return
    if int(x.coords[:, 0].min()) < 0:
        raise ValueError("coords: batch indices must be non-negative")
    n_unique = torch.unique(x.coords, dim=0).shape[0]
    if n_unique != len(x):
        raise ValueError(f"coords: expected unique rows, got {len(x) - n_unique} duplicates among {len(x)}")
