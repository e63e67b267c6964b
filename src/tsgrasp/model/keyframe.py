"""Keyframe streaming for a 4-D TSGrasp net without time taps: each frame's finest level made once.

The paper's formulation (Eq. 5) re-expresses the whole window in the newest camera frame at every push, so
every frame is re-voxelized and re-convolved although only one is new. If instead the window is expressed in
the frame of a *keyframe* camera ``K`` that stays fixed for a few pushes, a frame's voxels do not change
while ``K`` is kept, and in a net without time taps (``UNetConfig.time_taps=False``) neither does anything
its stem computes: the stem's kernels read only their own frame. So a stream can voxelize a frame and run
the stem on it once, when it is the newest (:func:`encode_keyed`), and each push assembles the window's
finest level from those pieces (:func:`predict_keyed`).

The levels above reuse what they can too. The first strided convolution (kernel 2, stride 2) adds each fine
site into its cell through the tap of its offset, time included, so a frame's part depends only on the parity
of its slot (:func:`share`), and the window's first level is the sum of its frames' parts. That level holds two
time slices (slots 0-1 and 2-3) that its block (no time taps) convolves apart, and a slice is the same pair of
frames at the same parities two pushes later, moved from slots 2-3 to 0-1: a stream keeps each slice
(:class:`KeyedSlice`) while its frames are in the window and makes only the newest slice per push (after a
re-keying push, whose frames are all new, the next push makes two). The second strided convolution adds the
two slices' parts the same way. The decoder runs restricted to the newest frame's rows, on the newest frame's
and the newest slice's own kernel maps (:class:`~tsgrasp.model.unet.OwnRows`). The result equals the full forward of the
window expressed in ``K`` (``tests/model/test_keyframe.py``). What changes against Eq. 5 is only the frame the
window is expressed in: grasps are predicted in ``K`` and rotated back into the newest camera. On validation
scenes the shipped ``tsgrasp-4`` scores the same AP with ``K`` up to three frames old as with the newest
(``scripts/keyframe_accuracy.py``); the stream re-keys every ``DetectorConfig.keyframe_every`` pushes.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from .. import sparse as sp
from ..sparse import kmap
from ..sparse.index import unique_rows
from ..sparse.tensor import CoordCache
from .heads import heads_where_confident
from .net import TSGraspNet
from .unet import ConvBNReLU, OwnRows


@dataclass
class Piece:
    """Sites at time 0 whose features enter a strided convolution (kernel 2, stride 2) as one unit."""

    x: sp.SparseTensor
    shares: dict[int, Tensor] = field(default_factory=dict, init=False)
    """The piece's part of the strided convolution, on its own cells, per time parity (made when needed)."""

    def cells(self) -> tuple[CoordCache, Tensor, kmap.KernelMap]:
        """The piece's stride-2 cells (time 0), each site's cell, and the site -> cell map (cached)."""
        cells, cell_of = kmap.downsample(self.x.cache, 2)
        return cells, cell_of, kmap.strided_map(self.x.cache, cells, 2, 2)

    def share(self, down: ConvBNReLU, parity: int) -> Tensor:
        """``(cells, C)`` the piece's part of ``down``'s convolution when its sites sit at time ``parity`` of
        their cells: the kernel reads fine site ``2·o + d`` through ``W[d]``, and ``d_t`` is the parity. The
        piece's own map (all sites at time 0) has pairs at ``d_t = 0`` only, so the kernel is handed over with
        that parity's taps in both time positions."""
        if parity not in self.shares:
            w = down.conv.weight
            taps = w.view(-1, 2, *w.shape[1:])[:, [parity, parity]].flatten(0, 1)
            self.shares[parity] = sp.sparse_conv(self.x.feats, taps, self.cells()[2])
        return self.shares[parity]

    def up_from(self, cell_rows: Tensor, parity: int) -> tuple[kmap.KernelMap, Tensor]:
        """The transposed stride-2 map onto the piece's sites from a coarser level holding its cells at rows
        ``cell_rows``, with the sites at time ``parity`` of their cells, and the coarse rows it reads (sorted):
        :class:`~tsgrasp.model.unet.OwnRows`' ``up``."""
        _, _, km = self.cells()
        coarse = cell_rows[km.out_idx.long()]
        read = torch.unique(coarse)
        counts = [0] * km.volume
        for k in range(0, km.volume, 2):  # the piece's own map has pairs at d_t = 0 (even offsets) only
            counts[k + parity] = km.bounds[k + 1] - km.bounds[k]
        up = kmap.KernelMap(torch.searchsorted(read, coarse).to(km.in_idx.dtype), km.in_idx,
                            tuple(itertools.accumulate(counts, initial=0)), len(read), km.n_in)
        up.out_once, up.out_sequential = True, km.in_sequential
        return up, read


@dataclass
class KeyedFrame(Piece):
    """One frame voxelized in the keyframe's grid and passed through the stem (``x``: its output)."""

    point_index: Tensor = None  # type: ignore[assignment]
    """``(P,)`` the stem row of each of the frame's points."""


@dataclass
class KeyedSlice(Piece):
    """One time slice of the window's first strided level after its block (``x``): the frames of slots
    ``2s`` and ``2s + 1`` (``members``, None where a slot is empty), summed at parities 0 and 1."""

    members: tuple[KeyedFrame | None, KeyedFrame | None] = (None, None)
    cell_rows: tuple[Tensor | None, Tensor | None] = (None, None)
    """For each member: the slice row of each of its cells."""


SliceCache = dict[tuple[int, int], KeyedSlice]
"""Slices a stream keeps between pushes, by the ids of their members (0 for an empty slot)."""


AUTO_KEYFRAME_EVERY = 4
"""What ``DetectorConfig(keyframe_every="auto")`` picks for a net :func:`keyable` accepts: the longest keyframe
life measured to keep the shipped tsgrasp-4's AP (``reports/keyframe``: ages 0-3 within 1.3 %, every interval
holding 1)."""


def keyable(net) -> bool:
    """Whether keyed streaming applies: a 4-D TSGrasp net without time taps (its stem reads only its own frame)."""
    cfg = getattr(net, "cfg", None)
    unet = getattr(cfg, "unet", None)
    return unet is not None and unet.D == 4 and not unet.time_taps and not getattr(cfg, "coarse", False)


def check_keyed(net: TSGraspNet) -> None:
    """Raise unless :func:`keyable` accepts ``net``."""
    if keyable(net):
        return
    cfg = getattr(net, "cfg", None)
    unet = getattr(cfg, "unet", None)
    got = "not a TSGrasp net" if unet is None else \
        f"D={unet.D}, time_taps={unet.time_taps}, fusion={getattr(cfg, 'fusion', '4d')}"
    raise ValueError(f"keyframe streaming needs a 4-D TSGrasp net without time taps (e.g. the shipped "
                     f"tsgrasp-4), got {got}")


def encode_keyed(net: TSGraspNet, points_K: Tensor) -> KeyedFrame:
    """Voxelize one frame's points ``(P, 3)`` (keyframe camera coordinates) and run the stem on it."""
    zeros = torch.zeros(len(points_K), dtype=torch.long, device=points_K.device)
    x = net.voxelize(points_K, zeros, zeros)
    return KeyedFrame(net.backbone.stem(x), point_index=x.cache.point_index)


def with_time(coords: Tensor, t: int) -> Tensor:
    c = coords.clone()
    c[:, -1] = t
    return c


def stack(pieces: list[Piece], times: list[int]) -> sp.SparseTensor:
    """The pieces' rows, one after the other, at time coordinate ``times[i]``."""
    coords = torch.cat([with_time(p.x.coords, t) for p, t in zip(pieces, times, strict=True)])
    return sp.SparseTensor(coords, torch.cat([p.x.feats for p in pieces]), pieces[0].x.stride)


def merge(down: ConvBNReLU, parts: list[tuple[Piece, int]]) -> tuple[sp.SparseTensor, list[Tensor]]:
    """``down`` (conv, BN, ReLU) over pieces, each at a time slot ``t`` (parity ``t mod 2`` within its cell, cell
    time ``t // 2``), on the union of their cells: unique cells in the parity-major order ``downsample`` gives,
    and each piece's row of every cell."""
    coords = [with_time(p.cells()[0].coords, t >> 1) for p, t in parts]
    unique, row = unique_rows(torch.cat(coords))
    shares = torch.cat([p.share(down, t & 1) for p, t in parts])
    feats = shares.new_zeros((len(unique), shares.shape[1])).index_add_(0, row, shares)
    if down.conv.bias is not None:
        feats = feats + down.conv.bias
    y = sp.SparseTensor(unique, feats, 2 * parts[0][0].x.stride)
    return down.relu(down.bn(y)), list(row.split([len(c) for c in coords]))


def make_slice(net: TSGraspNet, members: tuple[KeyedFrame | None, KeyedFrame | None]) -> KeyedSlice:
    """A time slice from its frames (at parities 0 and 1) through the first strided convolution and block."""
    present = [(f, parity) for parity, f in enumerate(members) if f is not None]  # slots 0 and 1 of its own
    pre, rows = merge(net.backbone.down[0], present)
    it = iter(rows)
    cell_rows = tuple(None if f is None else next(it) for f in members)
    return KeyedSlice(net.backbone.enc[0](pre), members=members, cell_rows=cell_rows)


def slice_key(members: tuple[KeyedFrame | None, KeyedFrame | None]) -> tuple[int, int]:
    return tuple(0 if f is None else id(f) for f in members)


def get_slice(net: TSGraspNet, members: tuple[KeyedFrame | None, KeyedFrame | None],
              cache: SliceCache | None) -> KeyedSlice:
    """The slice of ``members`` from ``cache`` (made and added if missing). A cached slice keeps its members
    alive, so no other frame can have their ids while it is cached."""
    key = slice_key(members)
    hit = None if cache is None else cache.get(key)
    if hit is None:
        hit = make_slice(net, members)
        if cache is not None:
            cache[key] = hit
    return hit


def slot_members(by_slot: dict[int, KeyedFrame], first: int) -> tuple[KeyedFrame | None, KeyedFrame | None]:
    return by_slot.get(first), by_slot.get(first + 1)


def predict_keyed(net: TSGraspNet, frames: list[KeyedFrame], slots: list[int], min_conf: float | None = None,
                  cache: SliceCache | None = None) -> dict[str, Tensor]:
    """Head outputs at each of the newest frame's (``frames[-1]``) points, in the keyframe's coordinates.

    ``slots``: each frame's time index (the newest ``net.cfg.frames - 1``); frames without points left out.
    ``cache``: slices kept from earlier pushes of the same keyframe, updated in place: it keeps the slices whose
    frames are all still in the window and gains this push's. A slice is made when a push first needs it: after
    a re-key (every frame new in the grid) the push makes its two slices and the next push the one at its slots
    0-1, instead of the re-keying push making all three (it is the slowest push already).
    """
    last = net.cfg.frames - 1
    if slots[-1] != last or sorted(set(slots)) != list(slots) or slots[0] < 0:
        raise ValueError(f"slots: expected increasing time indices in 0..{last} ending at {last}, got {slots}")
    bb, kernel = net.backbone, net.cfg.unet.block_kernel
    by_slot = dict(zip(slots, frames, strict=True))
    newest = frames[-1]
    x0 = stack(frames, slots)
    n, offset = len(newest.x), len(x0) - len(newest.x)
    own0 = kmap.submanifold_map(newest.x.cache, kernel, time_taps=False)
    if offset == 0:  # a one-frame window: its map is the level's (the time coordinate is all that differs)
        kmap.share_submanifold_map(x0.cache, kernel, False, own0)
    slices = {s: get_slice(net, slot_members(by_slot, 2 * s), cache) for s in sorted({t >> 1 for t in slots})}
    if cache is not None:
        for key in [key for key, sl in cache.items()
                    if not all(m is None or any(m is f for f in frames) for m in sl.members)]:
            del cache[key]
    order = sorted(slices)
    x1 = stack([slices[s] for s in order], order)
    starts = dict(zip(order, itertools.accumulate([len(slices[s].x) for s in order], initial=0), strict=False))
    # each frame's row of every fine site in the first level, for a stage computed in full (the level's own
    # strided map then needs no look-up), and the same from the first level into the second
    x0.cache.children[2] = (x1.cache, torch.cat([starts[t >> 1] + slices[t >> 1].cell_rows[t & 1][f.cells()[1]]
                                                 for f, t in zip(frames, slots, strict=True)]))
    pre2, rows2 = merge(bb.down[1], [(slices[s], s) for s in order])
    x1.cache.children[2] = (pre2.cache, torch.cat([r[slices[s].cells()[1]] for s, r in zip(order, rows2,
                                                                                          strict=True)]))
    top = last >> 1
    top_map = kmap.submanifold_map(slices[top].x.cache, kernel, False)
    if len(order) == 1:  # the level is one slice: its map is the slice's
        kmap.share_submanifold_map(x1.cache, kernel, False, top_map)
    own = {0: OwnRows(own0, offset, newest.up_from(starts[top] + slices[top].cell_rows[last & 1], last & 1)),
           1: OwnRows(top_map, starts[top], slices[top].up_from(rows2[order.index(top)], top & 1))}
    levels = bb.encode_from([x0, x1], pre2)
    feats = bb.decode_rows(levels, torch.arange(offset, offset + n, device=x0.device), own)
    per_voxel = heads_where_confident(net.heads, feats, min_conf)
    return {k: v[newest.point_index] for k, v in per_voxel.items()}


def rotate_outputs(out: dict[str, Tensor], R_latest_K: np.ndarray) -> dict[str, Tensor]:
    """Head outputs with their directions (``baseline``, ``approach``) rotated from the keyframe's camera
    coordinates into the newest camera's; widths and confidences do not depend on the frame."""
    R = torch.as_tensor(np.asarray(R_latest_K)[:3, :3], dtype=torch.float32)
    rotated = dict(out)
    for k in ("baseline", "approach"):
        if k in out:
            rotated[k] = out[k] @ R.to(out[k]).T
    return rotated
