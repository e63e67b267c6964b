"""Coordinate keys and the structures that answer ``key -> row`` queries (used by :mod:`.kmap`).

**Keys.** Each coordinate row ``[b, x, y, z(, t)]`` is packed into one int64 by mixed-radix encoding over its
bounding box widened by a margin (batch most significant, then x, y, z, t), so keys sort like the rows
lexicographically and a kernel offset ``d`` is a constant key shift: ``key(c + d) = key(c) + Δ(d)`` for every
``c + d`` inside the widened box. A ``ValueError`` is raised when the box needs more than 63 bits.

**Look-up.** Neighbour queries are ``key + Δ(d)``, one offset at a time (cache-sized vectors; materialising
all offsets' queries at once measured slower), answered either by a dense ``int32`` table over the box when
it has at most :data:`TABLE_MAX_CELLS` cells (a reused all -1 table, one scatter of row numbers, one
``take`` per offset, one reset), by an open-addressing :class:`HashTable` (O(N) memory whatever the box),
or by one ``torch.sort`` of the keys plus ``torch.searchsorted``. ``benchmarks/sparse_conv.py`` measures
all three: for the 3^4 map of a 4-frame scene (124k voxels, 9.7M cells) the table was about 4x faster than
sort; on the streaming scene's window (155k voxels, 90M cells) table 39 ms, hash 111 ms, sort 142 ms. So
``"auto"`` picks the table whenever it fits and the hash otherwise.

**Row order.** Only uniqueness is required of a coordinate set, but the sets this package makes
(:func:`~tsgrasp.sparse.voxelize`, :func:`~tsgrasp.sparse.kmap.downsample`) are *parity-major*: sorted by
the parity of the spatial coordinates (:func:`parity_code`, e.g. ``x&1, y&1, z&1, t&1`` read as a binary number), then
lexicographically. The sites with one stride-2 offset then form one contiguous run, so a 2-kernel stride-2
convolution reads its input without a gather and its transpose writes its output without a permutation
(``kmap.KernelMap.in_sequential``; the benchmark's k2s2 conv 7.5 -> 5.9 ms, its transpose 7.0 -> 5.6 ms).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

import torch
from torch import Tensor

from .tensor import CoordCache

log = logging.getLogger(__name__)

TABLE_MAX_CELLS = 1 << 27
"""Largest bounding-box volume (cells) answered with a dense look-up table (512 MB of int32). A 4-frame
window of an uncropped tabletop view is ~90M cells (1.4 x 1.0 x 1.4 m at 5 mm, times 6 time slots)."""
BACKENDS = ("auto", "table", "hash", "sort")
LARGE_BOX_BACKEND = "hash"
"""What ``"auto"`` uses when the box exceeds :data:`TABLE_MAX_CELLS`."""


@dataclass(frozen=True)
class KeyLayout:
    """Mixed-radix packing of coordinate rows inside ``[cmin - margin, cmax + margin]`` (batch: no margin)."""

    cmin: tuple[int, ...]
    cmax: tuple[int, ...]
    margin: int
    widths: tuple[int, ...]
    mult: tuple[int, ...]

    @classmethod
    def fit(cls, coords: Tensor, margin: int = 0) -> KeyLayout:
        """Layout for the bounding box of ``coords (N, 1 + D)`` widened by ``margin`` on spatial axes."""
        n_cols = coords.shape[1]
        if coords.shape[0] == 0:
            cmin = cmax = (0,) * n_cols
        else:
            lo, hi = torch.aminmax(coords, dim=0)
            cmin, cmax = tuple(lo.tolist()), tuple(hi.tolist())
        spans = (hi - lo + 1 for lo, hi in zip(cmin, cmax, strict=True))
        widths = tuple(w + (2 * margin if j else 0) for j, w in enumerate(spans))
        mult, m = [0] * n_cols, 1
        for j in reversed(range(n_cols)):
            mult[j], m = m, m * widths[j]
        if m >= 1 << 63:
            raise ValueError(
                f"coords: bounding box {widths} needs {(m - 1).bit_length()} bits, more than the 63 of an int64 key"
            )
        return cls(cmin, cmax, margin, widths, tuple(mult))

    @property
    def volume(self) -> int:
        return self.widths[0] * self.mult[0]

    def _base(self, device: torch.device) -> tuple[Tensor, Tensor]:
        low = [c - (self.margin if j else 0) for j, c in enumerate(self.cmin)]
        return torch.tensor(low, device=device), torch.tensor(self.mult, device=device)

    def pack(self, coords: Tensor) -> Tensor:
        """Keys ``(N,)`` of rows inside the widened box (Horner's scheme, one column at a time)."""
        cols = coords.T
        low = [c - (self.margin if j else 0) for j, c in enumerate(self.cmin)]
        key = cols[0] - low[0]
        for j in range(1, coords.shape[1]):
            key = key * self.widths[j] + (cols[j] - low[j])
        return key

    def unpack(self, keys: Tensor) -> Tensor:
        """Rows ``(N, 1 + D)`` from keys (inverse of :meth:`pack`)."""
        low, mult = self._base(keys.device)
        widths = torch.tensor(self.widths, device=keys.device)
        return torch.div(keys[:, None], mult, rounding_mode="floor") % widths + low

    def shift(self, offsets: Tensor) -> Tensor:
        """Key shift ``Δ(d) (K,)`` of spatial offsets ``(K, D)`` (valid while ``|d| <= margin``)."""
        return offsets @ torch.tensor(self.mult[1:], device=offsets.device)


class CoordIndex:
    """Packed keys of one coordinate set and the structure answering ``key -> row`` queries."""

    def __init__(self, coords: Tensor, margin: int, backend: str = "auto") -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
        self.layout = KeyLayout.fit(coords, margin)
        self.keys = self.layout.pack(coords)
        self.n = coords.shape[0]
        if backend == "auto":
            backend = "table" if self.layout.volume <= TABLE_MAX_CELLS else LARGE_BOX_BACKEND
        self.backend = backend
        if backend == "sort":
            self.sorted_keys, self.order = torch.sort(self.keys)
        elif backend == "hash":
            self.hash = HashTable(self.keys)

    def find(self, base: Tensor, shifts: Tensor) -> Tensor:
        """Rows ``(K, Q)`` holding ``base[q] + shifts[k]`` (or -1): every query must lie in the widened box.

        One offset at a time: each query vector stays cache-sized, which measured faster than materialising
        all ``K·Q`` queries at once.
        """
        K, Q = shifts.shape[0], base.shape[0]
        dtype = index_dtype(max(self.n, Q))
        if K == 0 or Q == 0 or self.n == 0:
            return torch.full((K, Q), -1, dtype=dtype, device=base.device)
        out = torch.empty((K, Q), dtype=dtype, device=base.device)
        shift = shifts.tolist()
        if self.backend == "table":
            table = _scratch_table(self.layout.volume, dtype, base.device)
            table[self.keys] = torch.arange(self.n, dtype=dtype, device=base.device)
            try:
                for k in range(K):
                    torch.take(table, base + shift[k], out=out[k])
            finally:
                table[self.keys] = -1  # back to all -1 in O(N), not O(volume)
            return out
        if self.backend == "hash":
            hashed = self.hash.hash(base)
            for k in range(K):
                out[k] = self.hash.find(base + shift[k], hashed + self.hash.hash_shift(shift[k]))
            return out
        last = self.n - 1
        for k in range(K):
            q = base + shift[k]
            pos = torch.searchsorted(self.sorted_keys, q).clamp_(max=last)
            out[k] = torch.where(self.sorted_keys[pos] == q, self.order[pos], -1)
        return out

    def find_pairs(self, base: Tensor, shifts: Tensor) -> tuple[list[Tensor], list[Tensor]]:
        """Per offset ``k``: the rows found for ``base + shifts[k]`` and the query indices that matched
        (both :func:`index_dtype`).

        With the table backend each offset is looked up and compacted while its ``Q`` results are still in
        cache, instead of writing the whole ``K x Q`` result and scanning it again (measured faster).
        """
        K, Q = shifts.shape[0], base.shape[0]
        if self.backend == "hash" and K and Q and self.n:
            hashed = self.hash.hash(base)
            return _compact(lambda shift: self.hash.find(base + shift, hashed + self.hash.hash_shift(shift)), shifts)
        if self.backend != "table" or K == 0 or Q == 0 or self.n == 0:
            found = self.find(base, shifts)
            rows = [(f >= 0).nonzero()[:, 0].to(found.dtype) for f in found]
            return [f[r] for f, r in zip(found, rows, strict=True)], rows
        dtype = index_dtype(max(self.n, Q))
        table = _scratch_table(self.layout.volume, dtype, base.device)
        table[self.keys] = torch.arange(self.n, dtype=dtype, device=base.device)
        try:
            return _compact(lambda shift: torch.take(table, base + shift), shifts)
        finally:
            table[self.keys] = -1


def _compact(lookup, shifts: Tensor) -> tuple[list[Tensor], list[Tensor]]:
    """Per shift: the rows ``lookup(shift)`` found (entries >= 0) and the query indices that found them."""
    hits, rows = [], []
    for shift in shifts.tolist():
        f = lookup(shift)
        r = (f >= 0).nonzero()[:, 0]
        hits.append(f[r])
        rows.append(r.to(f.dtype))
    return hits, rows


GOLDEN = 0x9E3779B97F4A7C15 - (1 << 64)
"""Fibonacci-hashing multiplier (2^64 / golden ratio) as a signed int64; products wrap modulo 2^64."""


class HashTable:
    """Open-addressing (linear probing) hash of unique int64 keys to their rows, at most 1/4 full.

    Fibonacci hashing ``slot = top bits of key·GOLDEN``: the product is linear in the key modulo 2^64, so the
    hashes of ``base + shift`` are ``hash(base) + shift·GOLDEN`` and a kernel map hashes its queries once.
    Memory is O(N) whatever the bounding box (the dense table needs one cell per box cell); on the streaming
    scene's 4-frame window (155k voxels in a 90M-cell box) its 3^4 map took 40 ms vs 140 ms with sort and
    search.
    """

    def __init__(self, keys: Tensor) -> None:
        n, device = keys.shape[0], keys.device
        self.bits = max(10, (4 * n - 1).bit_length())
        self.mask = (1 << self.bits) - 1
        rows = torch.full((1 << self.bits,), -1, dtype=index_dtype(n), device=device)
        todo = torch.arange(n, device=device)
        pos = self.slot(self.hash(keys))
        while todo.numel():  # insert; a key that finds its slot taken (or loses a race for it) moves one on
            free = rows[pos] == -1
            cand, cpos = todo[free], pos[free]
            rows[cpos] = cand.to(rows.dtype)
            won = rows[cpos] == cand
            todo = torch.cat([todo[~free], cand[~won]])
            pos = (torch.cat([pos[~free], cpos[~won]]) + 1) & self.mask
        self.rows = rows
        self.keys = torch.where(rows >= 0, keys[rows.clamp(min=0).long()], -1)

    @staticmethod
    def hash(keys: Tensor) -> Tensor:
        return keys * GOLDEN

    @staticmethod
    def hash_shift(shift: int) -> int:
        """``hash(key + shift) - hash(key)`` as an int64 (wrapped modulo 2^64)."""
        return (shift * GOLDEN + (1 << 63)) % (1 << 64) - (1 << 63)

    def slot(self, hashed: Tensor) -> Tensor:
        return (hashed >> (64 - self.bits)).bitwise_and_(self.mask)

    def find(self, q: Tensor, hashed: Tensor) -> Tensor:
        """Rows ``(Q,)`` of keys ``q`` (or -1), given ``hashed = hash(q)``."""
        pos = self.slot(hashed)
        key = self.keys.take(pos)
        miss = key != q
        out = self.rows.take(pos).masked_fill_(miss, -1)
        todo = miss.logical_and_(key >= 0).nonzero()[:, 0]  # collided with another key: probe on
        pos = pos[todo]
        while todo.numel():
            pos = (pos + 1) & self.mask
            key = self.keys.take(pos)
            hit = key == q[todo]
            out[todo[hit]] = self.rows.take(pos[hit])
            keep = ~hit & (key != -1)
            todo, pos = todo[keep], pos[keep]
        return out


def index_dtype(n: int) -> torch.dtype:
    """Row-index dtype of maps over at most ``n`` rows: int32 (half the memory traffic of int64; MKL's CSR
    product takes it without conversion) unless ``n`` needs 64 bits."""
    return torch.int32 if n < 2**31 else torch.long


_scratch = threading.local()


def _scratch_table(volume: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    """A per-thread, per-device look-up table of ``volume`` cells, all -1, reused between calls.

    Filling a fresh table cost more than all the look-ups (new pages: 39 ms for 9.7M cells on the benchmark
    machine); callers reset the cells they set, so the table stays -1 between uses. It is kept for the
    process's lifetime (at most :data:`TABLE_MAX_CELLS` cells); :func:`release_scratch` frees it.
    """
    tables = _scratch.__dict__.setdefault("tables", {})
    table = tables.get((device, dtype))
    if table is None or table.numel() < volume:
        table = tables[(device, dtype)] = torch.full((volume,), -1, dtype=dtype, device=device)
    return table[:volume]


def release_scratch() -> None:
    """Free this thread's look-up tables."""
    _scratch.__dict__.pop("tables", None)


UNIQUE_TABLE_CELLS_PER_ROW = 32
""":func:`unique_rows` marks a dense table instead of sorting when the box has at most this many cells per row."""


def parity_code(coords: Tensor) -> Tensor:
    """``(N,)`` uint8: the spatial coordinates' lowest bits as a binary number, first axis (x) most significant.

    It is the offset index ``k`` (:func:`kernel_offsets` order) of each site inside its stride-2 block.
    """
    code = torch.zeros(coords.shape[0], dtype=torch.uint8, device=coords.device)
    for j in range(1, coords.shape[1]):
        code = (code << 1) | (coords[:, j] & 1).to(torch.uint8)
    return code


def unique_rows(coords: Tensor) -> tuple[Tensor, Tensor]:
    """Unique rows of ``coords (N, 1 + D)`` in parity-major order and the row -> unique-row index ``(N,)``.

    Parity-major (see the module docstring): sorted by :func:`parity_code`, then lexicographically, so the
    sites of each stride-2 offset are one contiguous run of rows.

    A small bounding box (:data:`UNIQUE_TABLE_CELLS_PER_ROW`) is answered by marking the rows' cells in the
    scratch table and reading the marked cells back in key order, which needs no sort (the downsampling of
    the benchmark scene: 1.1 ms vs 3.9 ms for ``torch.unique``), then a byte-key sort by parity; a sparse box
    by ``torch.unique`` of keys with the parity code as their most significant digit (one sort for both).
    """
    layout = KeyLayout.fit(coords)
    keys = layout.pack(coords)
    n, spatial = keys.shape[0], coords.shape[1] - 1
    if n == 0:
        return coords[:0], keys
    parity_done = False
    if layout.volume > min(TABLE_MAX_CELLS, UNIQUE_TABLE_CELLS_PER_ROW * n):
        if spatial and layout.volume < 1 << (63 - spatial):
            keys = keys + parity_code(coords).long() * layout.volume
            parity_done = True
        cells, inverse = torch.unique(keys, return_inverse=True)
    else:
        table = _scratch_table(layout.volume, torch.int32, keys.device)
        table[keys] = 0
        cells = (table >= 0).nonzero()[:, 0]
        table[cells] = torch.arange(cells.shape[0], dtype=torch.int32, device=keys.device)
        inverse = table[keys].long()
        table[cells] = -1
    # Gathering one row per cell is cheaper than unpacking the keys (a division and a modulo per column).
    first = torch.empty(cells.shape[0], dtype=torch.long, device=keys.device)
    first[inverse] = torch.arange(n, device=keys.device)  # any row of each cell: they all hold its coordinates
    rows = coords.index_select(0, first)
    if spatial and not parity_done:  # lexicographic so far
        _, order = torch.sort(parity_code(rows), stable=True)  # a byte key: radix sort, ~0.4 ms for 124k rows
        rank = torch.empty_like(order)
        rank[order] = torch.arange(order.shape[0], device=order.device)
        rows, inverse = rows.index_select(0, order), rank.index_select(0, inverse)
    return rows, inverse


def coord_index(cache: CoordCache, margin: int, backend: str = "auto") -> CoordIndex:
    """The cached index of ``cache`` with at least ``margin`` (rebuilt when a larger one is needed)."""
    idx = cache.index
    if idx is None or idx.layout.margin < margin or (backend != "auto" and idx.backend != backend):
        idx = cache.index = CoordIndex(cache.coords, margin, backend)
    return idx
