"""The 4-D sparse U-Net backbone (MinkUNet14A layout) on :mod:`tsgrasp.sparse`.

Stem conv → 4 × (kernel-2 stride-2 conv + BN + ReLU + BasicBlock) → 4 × (transposed conv + BN + ReLU,
concatenate the skip, BasicBlock) → 1 × 1 conv. Time is convolved and strided like space: with 4 frames
t ∈ {0..3} becomes {0, 1} at stride 2 and a single slice from stride 4 on.

:meth:`SparseUNet.forward_rows` computes the output at a subset of the input sites only (a streaming window
needs its newest frame): working back from those rows, each decoder layer is evaluated only at the sites the
next layer reads (the :meth:`~tsgrasp.sparse.KernelMap.support` of its restricted kernel map), which is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from .. import sparse as sp
from ..sparse import kmap


@dataclass(frozen=True)
class UNetConfig:
    """Backbone widths and kernels."""

    widths: tuple[int, int, int, int, int, int, int, int] = (32, 64, 128, 256, 128, 128, 96, 96)
    """Output channels of the 4 encoder and 4 decoder blocks (MinkUNet14A's PLANES)."""
    init_dim: int = 32
    """Channels of the stem convolution."""
    out_dim: int = 128
    """Per-voxel feature width handed to the heads."""
    stem_kernel: int = 5
    """Stem kernel size (odd). The original config said 3 but its code used 5 (625 taps in 4-D)."""
    block_kernel: int = 3
    """Kernel size inside the residual blocks (odd)."""
    D: int = 4
    """Convolved dimensions: 4 for (x, y, z, t), 3 for single-frame networks."""
    in_channels: int = 1
    """Input feature width (1: points per voxel)."""
    time_taps: bool = True
    """4-D only. False: the stem's and blocks' kernels read only their own frame (offsets with ``d_t = 0``);
    frames then meet only in the strided convolutions and their transposes, at about a third of the look-ups and
    products of the levels holding several frames (``model.inflate.without_time_taps``). On clean depth the
    shipped TSGrasp-4's time taps had stayed near zero and dropping them left validation AP unchanged; under the
    underwater-stereo model its noisy-trained twin loses 15 % of its AP without them (``reports/time-taps``)."""

    def __post_init__(self) -> None:
        if len(self.widths) != 8 or min(self.widths) < 1:
            raise ValueError(f"widths must be 8 positive ints, got {self.widths}")
        for name in ("stem_kernel", "block_kernel"):
            k = getattr(self, name)
            if k < 1 or k % 2 == 0:
                raise ValueError(f"{name} must be a positive odd int, got {k}")
        if self.D not in (3, 4):
            raise ValueError(f"D must be 3 or 4, got {self.D}")
        if not self.time_taps and self.D != 4:
            raise ValueError(f"time_taps=False needs D=4 (a time axis), got D={self.D}")


class ConvBNReLU(nn.Module):
    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int, D: int, time_taps: bool = True) -> None:
        super().__init__()
        self.conv = sp.Conv(c_in, c_out, kernel, stride, D=D, time_taps=time_taps)
        self.bn = sp.BatchNorm(c_out)
        self.relu = sp.ReLU()

    def forward(self, x: sp.SparseTensor) -> sp.SparseTensor:
        return self.relu(self.bn(self.conv(x)))


class UpBNReLU(nn.Module):
    def __init__(self, c_in: int, c_out: int, D: int) -> None:
        super().__init__()
        self.conv = sp.ConvTranspose(c_in, c_out, 2, 2, D=D)
        self.bn = sp.BatchNorm(c_out)
        self.relu = sp.ReLU()

    def forward(self, x: sp.SparseTensor, target: sp.SparseTensor) -> sp.SparseTensor:
        return self.relu(self.bn(self.conv(x, target)))


Rows = Tensor | None
"""Sorted row indices into a level's sites; None means every site."""


def conv_on(conv: sp.Conv | sp.ConvTranspose, feats: Tensor, km: kmap.KernelMap) -> Tensor:
    """``conv`` applied with kernel map ``km`` (e.g. a restricted one) to plain feature rows."""
    out = sp.sparse_conv(feats, conv.weight, km)
    return out if conv.bias is None else out + conv.bias


def pointwise(conv: sp.Conv, feats: Tensor) -> Tensor:
    """A 1 x 1 convolution of plain feature rows (in their dtype, as the sparse convolutions return theirs,
    also where a bf16 autocast makes the product bf16)."""
    out = (feats @ conv.weight[0]).to(feats.dtype)
    return out if conv.bias is None else out + conv.bias


def _select(feats: Tensor, rows: Rows, within: Rows) -> Tensor:
    """Rows ``rows`` of features given at ``within`` (both sorted; None = all)."""
    if rows is None:
        return feats
    if within is None:
        return feats[rows]
    return feats[torch.searchsorted(within, rows)]


class BasicBlock(nn.Module):
    """conv → BN → ReLU → conv → BN, plus the (1 × 1-projected when widths differ) input, → ReLU."""

    def __init__(self, c_in: int, c_out: int, kernel: int, D: int, time_taps: bool = True) -> None:
        super().__init__()
        self.conv1 = sp.Conv(c_in, c_out, kernel, D=D, time_taps=time_taps)
        self.bn1 = sp.BatchNorm(c_out)
        self.conv2 = sp.Conv(c_out, c_out, kernel, D=D, time_taps=time_taps)
        self.bn2 = sp.BatchNorm(c_out)
        self.relu = sp.ReLU()
        self.project = None
        if c_in != c_out:
            self.project = nn.ModuleDict({"conv": sp.Conv(c_in, c_out, 1, D=D), "bn": sp.BatchNorm(c_out)})

    def forward(self, x: sp.SparseTensor) -> sp.SparseTensor:
        out = self.bn2(self.conv2(self.relu(self.bn1(self.conv1(x)))))
        skip = x if self.project is None else self.project["bn"](self.project["conv"](x))
        return self.relu(out.replace(out.feats + skip.feats))

    def forward_rows(self, feats: Tensor, stage: Stage) -> Tensor:
        """Output at ``stage.out_rows`` from input ``feats`` given at ``stage.in_rows``."""
        h = torch.relu(nn.BatchNorm1d.forward(self.bn1, conv_on(self.conv1, feats, stage.map1)))
        h = nn.BatchNorm1d.forward(self.bn2, conv_on(self.conv2, h, stage.map2))
        skip = _select(feats, stage.out_rows, stage.in_rows)
        if self.project is not None:
            skip = nn.BatchNorm1d.forward(self.project["bn"], pointwise(self.project["conv"], skip))
        return torch.relu(h + skip)


@dataclass
class Stage:
    """One decoder stage restricted to the rows a later stage reads (None rows: every site)."""

    out_rows: Rows
    map2: kmap.KernelMap  # conv2: mid rows -> out rows
    map1: kmap.KernelMap  # conv1: block-input rows -> mid rows
    in_rows: Rows  # block input (up-conv output and skip) rows
    up_map: kmap.KernelMap  # transposed conv: coarse rows -> block-input rows
    coarse_rows: Rows  # what the stage reads from the coarser level


def restrict_block(km: kmap.KernelMap, rows: Tensor) -> tuple[kmap.KernelMap, kmap.KernelMap, Tensor]:
    """A block's two convolutions restricted to output ``rows`` of its map ``km``: conv2's map, conv1's map and
    the block-input rows conv1 reads."""
    map2, mid = km.restricted(rows)
    # mid holds rows (the centre offset); when it holds nothing else (a kernel without time taps on whole
    # frames) conv1's map is conv2's, and so is its scatter plan
    map1, block_in = (map2, mid) if len(mid) == len(rows) else km.restricted(mid)
    return map2, map1, block_in


@dataclass
class OwnRows:
    """Rows ``offset .. offset + km.n_out`` of a level are one piece (a frame, a time slice) whose own block map
    is ``km``: with kernels that read no other frame, the level's map restricted to rows of the piece is ``km``'s.
    ``up``: the transposed stride-2 map from the next level onto all of the piece's rows (output ``j`` = piece
    row ``j``) and the next level's rows it reads (sorted; its input ``i`` is row ``up[1][i]``)."""

    km: kmap.KernelMap
    offset: int
    up: tuple[kmap.KernelMap, Tensor]

    def stage(self, need: Tensor) -> Stage:
        """The decoder stage writing level rows ``need`` (sorted, all in the piece)."""
        n, local = self.km.n_out, need - self.offset
        if len(need) == n:  # the whole piece: its map is itself (and keeps the scatter plan it has)
            map2 = map1 = self.km
            block = torch.arange(n, device=need.device)
        else:
            map2, map1, block = restrict_block(self.km, local)
        up_map, read = self.up
        if len(block) != n:
            up_map, rows = up_map.restricted(block)
            read = read[rows]
        return Stage(need, map2, map1, block + self.offset, up_map, read)


RESTRICT_MAX_FRACTION = 0.6
"""A decoder stage is restricted only when its outputs are at most this share of the level's sites (the
restricted maps and their scatter plans are built per call and must cost less than the work they skip)."""


class SparseUNet(nn.Module):
    """``forward(x: SparseTensor (N, in_channels)) -> SparseTensor (N, out_dim)`` on the same coordinates."""

    def __init__(self, cfg: UNetConfig = UNetConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        D, k, w, tt = cfg.D, cfg.block_kernel, cfg.widths, cfg.time_taps
        self.stem = ConvBNReLU(cfg.in_channels, cfg.init_dim, cfg.stem_kernel, 1, D, tt)
        self.down = nn.ModuleList()
        self.enc = nn.ModuleList()
        c = cfg.init_dim
        skips = [c]
        for i in range(4):
            self.down.append(ConvBNReLU(c, c, 2, 2, D))
            self.enc.append(BasicBlock(c, w[i], k, D, tt))
            c = w[i]
            skips.append(c)
        self.up = nn.ModuleList()
        self.dec = nn.ModuleList()
        for j in range(4):
            skip_c = skips[3 - j]
            self.up.append(UpBNReLU(c, w[4 + j], D))
            self.dec.append(BasicBlock(w[4 + j] + skip_c, w[4 + j], k, D, tt))
            c = w[4 + j]
        self.final = sp.Conv(c, cfg.out_dim, 1, D=D, bias=True)

    def forward(self, x: sp.SparseTensor) -> sp.SparseTensor:
        skips = self.encode(x)
        out = skips.pop()  # the bottleneck is not a skip
        for up, dec in zip(self.up, self.dec, strict=True):
            skip = skips.pop()
            out = dec(sp.cat(up(out, skip), skip))
        return self.final(out)

    def encode(self, x: sp.SparseTensor) -> list[sp.SparseTensor]:
        """Stem and encoder outputs, finest first (the skips and the bottleneck)."""
        return self.encode_from([self.stem(x)])

    def encode_from(self, levels: list[sp.SparseTensor], down_out: sp.SparseTensor | None = None) -> list[
            sp.SparseTensor]:
        """:meth:`encode` continued from its first ``len(levels)`` levels (finest first, e.g. assembled from frames
        a stream already passed through the stem) and, if given, the next level's strided convolution output
        (after its BN and ReLU)."""
        levels = list(levels)
        for i in range(len(levels) - 1, 4):
            levels.append(self.enc[i](down_out if down_out is not None else self.down[i](levels[-1])))
            down_out = None
        return levels

    def plan_rows(self, levels: list[sp.SparseTensor], rows: Tensor,
                  own: dict[int, OwnRows] | None = None) -> list[Stage | None]:
        """Decoder stages restricted backwards from the final ``rows`` (None: compute the stage fully).

        ``own[i]``: the rows level ``i`` must give lie in one piece of it whose sites' kernels read only that
        piece (a frame or a time slice of a net without time taps, :class:`OwnRows`), so the stage restricts the
        piece's own maps; the level's map is never built, nor its strided map to the next level.
        """
        plan: list[Stage | None] = []
        need: Rows = rows
        for j in reversed(range(4)):
            fine, coarse = levels[3 - j], levels[4 - j]
            if need is None or len(need) > RESTRICT_MAX_FRACTION * len(fine):
                plan.extend([None] * (j + 1))
                break
            piece = (own or {}).get(3 - j)
            if piece is not None:
                plan.append(piece.stage(need))
            else:
                km = kmap.submanifold_map(fine.cache, self.cfg.block_kernel, self.cfg.time_taps)
                map2, map1, block_in = restrict_block(km, need)
                up_map, coarse_in = kmap.strided_map(fine.cache, coarse.cache, 2, 2).transposed().restricted(block_in)
                plan.append(Stage(need, map2, map1, block_in, up_map, coarse_in))
            need = plan[-1].coarse_rows
        return plan[::-1]

    def forward_rows(self, x: sp.SparseTensor, rows: Tensor) -> Tensor:
        """``forward(x).feats[rows]`` for sorted unique ``rows``, computing the decoder only where needed.

        Eval mode only: batch-norm over a subset of the sites would use other statistics in training.
        """
        return self.decode_rows(self.encode(x), rows)

    def decode_rows(self, levels: list[sp.SparseTensor], rows: Tensor, own: dict[int, OwnRows] | None = None) -> Tensor:
        """The decoder of :meth:`forward_rows` on encoder ``levels`` (finest first; ``own``: see :meth:`plan_rows`)."""
        if self.training:
            raise RuntimeError("forward_rows: expected eval mode (batch statistics need every site)")
        levels = list(levels)
        out = levels.pop()
        feats, feats_rows = out.feats, None
        for j, stage in enumerate(self.plan_rows([*levels, out], rows, own)):
            skip = levels.pop()
            if stage is None:  # the whole level, as in forward()
                out = self.dec[j](sp.cat(self.up[j](out.replace(feats), skip), skip))
                feats = out.feats
                continue
            up = self.up[j]
            h = torch.relu(nn.BatchNorm1d.forward(up.bn, conv_on(up.conv, _select(feats, stage.coarse_rows, feats_rows),
                                                                  stage.up_map)))
            h = torch.cat([h, _select(skip.feats, stage.in_rows, None)], 1)
            feats, feats_rows = self.dec[j].forward_rows(h, stage), stage.out_rows
        return pointwise(self.final, _select(feats, rows, feats_rows))
