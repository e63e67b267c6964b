"""Kernel maps: which input rows each output row reads through each kernel offset.

Neighbour look-ups go through :mod:`.index` (packed keys; dense table, hash or sort). Odd submanifold
kernels query only the offsets after the centre: the pairs of ``-d`` are those of ``d`` swapped.
**Kernel offsets** (:func:`kernel_offsets`) are ordered lexicographically, first axis (x) slowest, each axis
ascending. Odd kernels are centred (``-r .. r``); even kernels are anchored at the output site and extend
forward (``0 .. k-1``), so a 2-kernel with stride 2 reads exactly the fine sites ``2·o .. 2·o + 1``.

**Maps.** A :class:`KernelMap` holds, for each offset ``k``, the pairs ``(in_idx, out_idx)`` such that output
row ``out`` reads input row ``in`` through weight ``W[k]``:

- submanifold (stride 1): out coords = in coords, pair when ``in = out + d``;
- strided (stride ``s``): out coords = ``unique(floor(c / s))`` whatever the kernel, pair when ``in = s·out + d``
  (a kernel equal to an even stride needs no look-up: each fine site is in exactly one block);
- transposed: the strided map of (target fine set → coarse set) with ``in``/``out`` swapped.
"""

from __future__ import annotations

import itertools
import logging
import warnings
from dataclasses import dataclass, field

import torch
from torch import Tensor

from .index import coord_index, index_dtype, unique_rows
from .tensor import CoordCache

log = logging.getLogger(__name__)


def kernel_offsets(kernel_size: int, D: int, device: torch.device | str = "cpu") -> Tensor:
    """Kernel offsets ``(kernel_size**D, D)`` int64 in lexicographic order (see the module docstring)."""
    if kernel_size < 1:
        raise ValueError(f"kernel_size: expected >= 1, got {kernel_size}")
    lo = -(kernel_size // 2) if kernel_size % 2 else 0
    axis = range(lo, lo + kernel_size)
    return torch.tensor(list(itertools.product(axis, repeat=D)), dtype=torch.long, device=device).reshape(-1, D)


def time_tap_mask(kernel_size: int) -> Tensor:
    """``(kernel_size**4,)`` bool: the offsets of a 4-D kernel that read another frame (``d_t != 0``)."""
    return kernel_offsets(kernel_size, 4)[:, 3] != 0


class KernelMap:
    """Pairs ``(in_idx, out_idx)`` per kernel offset, concatenated; offset ``k`` owns ``bounds[k]:bounds[k+1]``.

    Indices are :func:`index_dtype` (int32 below 2^31 rows).

    ``identity`` is the offset whose pairs are ``(i, i)`` for every row (the centre of a submanifold map); its
    segment is empty and convolutions apply it as one dense matmul. ``symmetric`` marks maps whose offset
    ``K-1-k`` holds the pairs of offset ``k`` swapped (odd submanifold kernels), so the transposed map is
    the map itself with the offsets reversed.
    """

    def __init__(
        self,
        in_idx: Tensor,
        out_idx: Tensor,
        bounds: tuple[int, ...],
        n_in: int,
        n_out: int,
        identity: int | None = None,
        symmetric: bool = False,
        in_once: bool = False,
    ) -> None:
        self.in_idx, self.out_idx, self.bounds = in_idx, out_idx, bounds
        self.n_in, self.n_out, self.identity, self.symmetric = n_in, n_out, identity, symmetric
        self.in_once = in_once
        """Every input row is in exactly one pair (non-overlapping strided maps)."""
        self.out_once = False
        """Every output row is in exactly one pair (their transposes): outputs are written, not accumulated."""
        self.in_sequential = False
        """``in_idx`` is ``arange(n_in)``: offset ``k`` reads the contiguous input rows ``bounds[k]:bounds[k+1]``
        (a 2-kernel stride-2 map of parity-major rows)."""
        self.out_sequential = False
        """``out_idx`` is ``arange(n_out)`` (the transpose of such a map): products land in output order."""
        self._plan: list[ScatterGroup] | None = None
        self._transposed: KernelMap | None = None
        self._out_order: Tensor | None = None
        self._in_views: tuple[Tensor, ...] | None = None
        self.counts = [hi - lo for lo, hi in itertools.pairwise(bounds)]
        """Pairs per offset: ``bounds`` as sizes (what ``Tensor.split`` takes)."""

    def in_views(self) -> tuple[Tensor, ...]:
        """``in_idx`` of each offset, as views made once (one ``split`` instead of a slice per offset and call:
        every convolution on the map, and its backward, reads them)."""
        if self._in_views is None:
            self._in_views = self.in_idx.split(self.counts)
        return self._in_views

    @property
    def volume(self) -> int:
        """Number of kernel offsets K."""
        return len(self.bounds) - 1

    @property
    def n_pairs(self) -> int:
        return self.bounds[-1] + (self.n_in if self.identity is not None else 0)

    def restricted(self, out_rows: Tensor) -> tuple[KernelMap, Tensor]:
        """The pairs writing ``out_rows`` (sorted, unique) and the sorted input rows they read.

        In the returned map output ``j`` is ``out_rows[j]`` and input ``i`` is ``in_rows[i]``. Used to evaluate
        a layer only where later layers read it (the newest frame of a streaming window). One vectorised pass
        over all pairs (the kept pairs stay grouped by offset); the identity offset of a submanifold map
        becomes explicit pairs.
        """
        device, dtype = self.in_idx.device, self.in_idx.dtype
        m = len(out_rows)
        out_pos = torch.full((self.n_out,), -1, dtype=dtype, device=device)
        out_pos[out_rows] = torch.arange(m, dtype=dtype, device=device)
        pos = out_pos[self.out_idx]
        keep = (pos >= 0).nonzero()[:, 0]
        counts = torch.searchsorted(keep, torch.tensor(self.bounds, device=device)).diff().tolist()
        outs, ins = pos[keep], self.in_idx[keep]
        if self.identity is not None:  # its segment is empty: splice the (row, row) pairs in at its place
            at = sum(counts[: self.identity])
            outs = torch.cat([outs[:at], torch.arange(m, dtype=dtype, device=device), outs[at:]])
            ins = torch.cat([ins[:at], out_rows.to(dtype), ins[at:]])
            counts[self.identity] = m
        needed = torch.zeros(self.n_in, dtype=torch.bool, device=device)
        needed[ins] = True
        in_rows = needed.nonzero()[:, 0]
        in_pos = torch.empty(self.n_in, dtype=dtype, device=device)
        in_pos[in_rows] = torch.arange(len(in_rows), dtype=dtype, device=device)
        sub = KernelMap(in_pos[ins], outs, _bounds(counts), len(in_rows), m)
        sub.out_once = self.out_once
        return sub, in_rows

    def transposed(self) -> KernelMap:
        """The same pairs with inputs and outputs swapped (for transposed convolution), cached."""
        if self._transposed is None:
            t = KernelMap(self.out_idx, self.in_idx, self.bounds, self.n_out, self.n_in, self.identity, self.symmetric)
            t.out_once, t.in_once, t._transposed = self.in_once, self.out_once, self
            t.out_sequential, t.in_sequential = self.in_sequential, self.out_sequential
            self._transposed = t
        return self._transposed

    def out_order(self) -> Tensor:
        """For ``out_once`` maps: the pair writing each output row (the inverse permutation of ``out_idx``)."""
        if not self.out_once:
            raise ValueError("out_order: expected a map whose every output row is in exactly one pair")
        if self._out_order is None:
            order = torch.empty_like(self.out_idx)
            order[self.out_idx] = torch.arange(self.n_out, dtype=order.dtype, device=order.device)
            self._out_order = order
        return self._out_order

    def scatter_plan(self) -> list[ScatterGroup]:
        """Offsets grouped into runs of at most :data:`PAIR_CHUNK` pairs, each with its ``out`` CSR pattern.

        A convolution writes the products of one group's pairs into a ``(pairs, C_out)`` buffer and adds it
        into the output with one CSR sparse-dense product (``out += S @ Y``, ``S[o, p] = 1`` where pair ``p``
        writes output ``o``), measured 2-3x faster on CPU than ``index_add_`` of the same rows.
        """
        if self._plan is None:
            self._plan = _scatter_plan(self)
        return self._plan


@dataclass(frozen=True)
class ScatterGroup:
    """Offsets ``k0 .. k1-1`` (pairs ``start .. stop``) and the CSR pattern of their output rows."""

    k0: int
    k1: int
    start: int
    stop: int
    crow: Tensor
    col: Tensor
    _matrices: dict = field(default_factory=dict, repr=False, compare=False)

    def matrix(self, n_out: int, dtype: torch.dtype) -> Tensor:
        """``S (n_out, stop - start)`` CSR with unit values in ``dtype``, built once per dtype (every conv on
        the map and its backward reuse it: one allocation and one parallel fill fewer per call)."""
        key = (n_out, dtype)
        if key not in self._matrices:
            n = self.stop - self.start
            ones = torch.ones(n, dtype=dtype, device=self.col.device)
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
                self._matrices[key] = torch.sparse_csr_tensor(self.crow, self.col, ones, (n_out, n),
                                                              check_invariants=False)
        return self._matrices[key]


PAIR_CHUNK = 1 << 17
"""Most pairs whose products a convolution holds at once: scratch of PAIR_CHUNK·C_out values, small enough
to be recycled by the allocator (larger buffers are fresh pages, measured 30% slower; smaller, more CSR passes)."""


def _scatter_plan(kmap: KernelMap) -> list[ScatterGroup]:
    """Group offsets and sort each group's pairs by output row with one stable sort.

    The pairs of a group are offset-major, so a stable sort by output row keeps each row's pairs in offset
    order. It replaced a counting sort (per offset one gather and two scatters, which ranked each pair by the
    earlier offsets reaching its row; the same CSR): torch 2.13 on the 2-core AMD benchmark VM built the
    streaming window's plans in 4.4 vs 11.1 ms (TSGrasp-1), 5.1 vs 12.5 (coarse fusion), 49 vs 87 (TSGrasp-4);
    a whole push 216 vs 227, 237 vs 237 and 697 vs 720 ms (medians of 21 pushes, three interleaved rounds).
    """
    groups, b, k0, device = [], kmap.bounds, 0, kmap.out_idx.device
    while k0 < kmap.volume:
        k1 = k0 + 1
        while k1 < kmap.volume and b[k1 + 1] - b[k0] <= PAIR_CHUNK:
            k1 += 1
        start, stop = b[k0], b[k1]
        if stop > start:
            dtype = index_dtype(max(kmap.n_out, stop - start) + 1)
            crow = torch.zeros(kmap.n_out + 1, dtype=dtype, device=device)
            out = kmap.out_idx[start:stop]
            crow[1:] = torch.cumsum(torch.bincount(out, minlength=kmap.n_out), 0)
            col = torch.sort(out, stable=True)[1].to(dtype)
            groups.append(ScatterGroup(k0, k1, start, stop, crow, col))
        k0 = k1
    return groups


def _bounds(counts: list[int]) -> tuple[int, ...]:
    return tuple(itertools.accumulate(counts, initial=0))


def _concat_pairs(hits: list[Tensor], rows: list[Tensor], device: torch.device) -> tuple[Tensor, Tensor, list[int]]:
    """Per-offset pair lists → concatenated ``(found rows, query rows, count per k)`` in k-major order."""
    if not rows:
        empty = torch.empty(0, dtype=torch.int32, device=device)
        return empty, empty, []
    return torch.cat(hits), torch.cat(rows), [len(r) for r in rows]


def build_submanifold_map(cache: CoordCache, kernel_size: int, backend: str = "auto",
                          time_taps: bool = True) -> KernelMap:
    """Map of a stride-1 convolution whose outputs are the inputs' sites (see the module docstring).

    ``time_taps=False`` (4-D only) keeps the offsets with zero time displacement: each site reads its own
    frame, and the offsets reading another frame get no pairs (their weights are never read).
    """
    n, D, device = cache.coords.shape[0], cache.D, cache.coords.device
    offsets = kernel_offsets(kernel_size, D, device)
    K = offsets.shape[0]
    empty = torch.empty(0, dtype=torch.int32, device=device)
    if not time_taps and D != 4:
        raise ValueError(f"time_taps=False: expected 4-D coordinates (x, y, z, t), got D={D}")
    if n == 0:
        return KernelMap(empty, empty, (0,) * (K + 1), 0, 0)
    index = coord_index(cache, kernel_size - 1 if kernel_size % 2 == 0 else kernel_size // 2, backend)
    if kernel_size % 2 == 0:
        found, rows, counts = _concat_pairs(*_pairs_at(index, offsets, time_taps), device)
        return KernelMap(found, rows, _bounds(counts), n, n)
    # Odd kernels are symmetric: offset K-1-k is -d_k, whose pairs are those of d_k swapped. Query half; the
    # mirrored half is the same per-offset lists in reverse order with in and out exchanged.
    centre = K // 2
    hits, rows = _pairs_at(index, offsets[centre + 1 :], time_taps)
    counts = [len(r) for r in rows]
    in_idx = torch.cat([*rows[::-1], *hits]) if rows else empty
    out_idx = torch.cat([*hits[::-1], *rows]) if rows else empty
    return KernelMap(in_idx, out_idx, _bounds([*counts[::-1], 0, *counts]), n, n, identity=centre, symmetric=True)


def _pairs_at(index, offsets: Tensor, time_taps: bool) -> tuple[list[Tensor], list[Tensor]]:
    """``index.find_pairs`` of every site for each offset; without ``time_taps`` only the offsets with
    ``d_t = 0`` are looked up and the others get empty pair lists (so the map keeps one segment per offset)."""
    if time_taps:
        return index.find_pairs(index.keys, index.layout.shift(offsets))
    same_frame = offsets[:, -1] == 0
    found, rows = index.find_pairs(index.keys, index.layout.shift(offsets[same_frame]))
    empty = torch.empty(0, dtype=index_dtype(index.n), device=offsets.device)
    hits_all, rows_all = [empty] * len(offsets), [empty] * len(offsets)
    for j, k in enumerate(same_frame.nonzero()[:, 0].tolist()):
        hits_all[k], rows_all[k] = found[j], rows[j]
    return hits_all, rows_all


def downsample(cache: CoordCache, stride: int) -> tuple[CoordCache, Tensor]:
    """Coarse coordinate set ``unique(floor(c / stride))`` (parity-major) and the fine-row -> coarse-row index."""
    if stride in cache.children:
        return cache.children[stride]
    coords = cache.coords.clone()
    if stride & (stride - 1) == 0:  # an arithmetic shift is floor division by a power of two, and cheaper
        coords[:, 1:] >>= stride.bit_length() - 1
    else:
        coords[:, 1:] = torch.div(coords[:, 1:], stride, rounding_mode="floor")
    unique, inverse = unique_rows(coords)
    child = CoordCache(unique, cache.stride * stride)
    cache.children[stride] = (child, inverse)
    return child, inverse


def build_strided_map(
    fine: CoordCache, coarse: CoordCache, kernel_size: int, stride: int, backend: str = "auto"
) -> KernelMap:
    """Map from ``fine`` rows to ``coarse`` rows: output ``o`` reads ``stride·o + d`` (module docstring)."""
    D, device = fine.D, fine.coords.device
    offsets = kernel_offsets(kernel_size, D, device)
    K = offsets.shape[0]
    n_in, n_out = fine.coords.shape[0], coarse.coords.shape[0]
    dtype = index_dtype(max(n_in, n_out))
    empty = torch.empty(0, dtype=dtype, device=device)
    if n_in == 0 or n_out == 0:
        return KernelMap(empty, empty, (0,) * (K + 1), n_in, n_out)
    child = fine.children.get(stride)
    if kernel_size == stride and stride % 2 == 0 and child is not None and child[0] is coarse:
        # Non-overlapping even kernel: each fine site belongs to exactly one (coarse site, offset); no look-up.
        inverse = child[1]
        rel = fine.coords[:, 1:] - stride * coarse.coords[inverse, 1:]
        k = (rel * stride ** torch.arange(D - 1, -1, -1, device=device)).sum(1)
        counts = torch.bincount(k, minlength=K).tolist()
        if bool((k[1:] >= k[:-1]).all()):  # parity-major rows (voxelize, downsample): already grouped by offset
            km = KernelMap(torch.arange(n_in, dtype=dtype, device=device), inverse.to(dtype), _bounds(counts),
                           n_in, n_out, in_once=True)
            km.in_sequential = True
            return km
        if K <= 256:  # a byte key gets PyTorch's radix sort: 0.4 ms vs 3.5 ms for int64 on 124k rows
            k = k.to(torch.uint8)
        _, order = torch.sort(k, stable=True)
        return KernelMap(order.to(dtype), inverse[order].to(dtype), _bounds(counts), n_in, n_out, in_once=True)
    index = coord_index(fine, kernel_size - 1, backend)
    lay = index.layout
    base = coarse.coords.clone()
    base[:, 1:] *= stride
    # Keep coarse sites whose kernel window can touch the fine box; their queries then stay in the widened box.
    lo = torch.tensor(lay.cmin, device=device)
    hi = torch.tensor(lay.cmax, device=device)
    dmin, dmax = int(offsets.min()), int(offsets.max())
    lo[1:] -= dmax
    hi[1:] -= dmin
    keep = ((base >= lo) & (base <= hi)).all(1).nonzero()[:, 0]
    found, rows, counts = _concat_pairs(*index.find_pairs(lay.pack(base[keep]), lay.shift(offsets)), device)
    return KernelMap(found, keep.to(dtype)[rows], _bounds(counts), n_in, n_out)


def _submanifold_key(kernel_size: int, time_taps: bool) -> tuple:
    return ("submanifold", kernel_size) if time_taps else ("submanifold", kernel_size, "no time taps")


def submanifold_map(cache: CoordCache, kernel_size: int, time_taps: bool = True) -> KernelMap:
    """Cached :func:`build_submanifold_map`."""
    key = _submanifold_key(kernel_size, time_taps)
    if key not in cache.maps:
        cache.maps[key] = build_submanifold_map(cache, kernel_size, time_taps=time_taps)
    return cache.maps[key]


def share_submanifold_map(cache: CoordCache, kernel_size: int, time_taps: bool, km: KernelMap) -> None:
    """Cache ``km`` as ``cache``'s submanifold map: the caller knows it is that map (e.g. another coordinate set's
    with the same sites in the same order), so :func:`submanifold_map` does not build it again."""
    if km.n_in != len(cache.coords) or km.n_out != len(cache.coords):
        raise ValueError(f"km: expected a {len(cache.coords)} x {len(cache.coords)} map, got {km.n_in} x {km.n_out}")
    cache.maps[_submanifold_key(kernel_size, time_taps)] = km


def strided_map(fine: CoordCache, coarse: CoordCache, kernel_size: int, stride: int) -> KernelMap:
    """Cached :func:`build_strided_map` (stored on ``fine``; shared by a strided conv and its transpose)."""
    key = ("strided", kernel_size, stride, id(coarse))
    hit = fine.maps.get(key)
    if hit is None or hit[0] is not coarse:
        hit = fine.maps[key] = (coarse, build_strided_map(fine, coarse, kernel_size, stride))
    return hit[1]
