"""The 4-D sparse U-Net backbone (MinkUNet14A layout) on :mod:`tsgrasp.sparse`.

Stem conv → 4 × (kernel-2 stride-2 conv + BN + ReLU + BasicBlock) → 4 × (transposed conv + BN + ReLU,
concatenate the skip, BasicBlock) → 1 × 1 conv. Time is convolved and strided like space: with 4 frames
t ∈ {0..3} becomes {0, 1} at stride 2 and a single slice from stride 4 on.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import nn

from .. import sparse as sp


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

    def __post_init__(self) -> None:
        if len(self.widths) != 8 or min(self.widths) < 1:
            raise ValueError(f"widths must be 8 positive ints, got {self.widths}")
        for name in ("stem_kernel", "block_kernel"):
            k = getattr(self, name)
            if k < 1 or k % 2 == 0:
                raise ValueError(f"{name} must be a positive odd int, got {k}")
        if self.D not in (3, 4):
            raise ValueError(f"D must be 3 or 4, got {self.D}")


class ConvBNReLU(nn.Module):
    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int, D: int) -> None:
        super().__init__()
        self.conv = sp.Conv(c_in, c_out, kernel, stride, D=D)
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


class BasicBlock(nn.Module):
    """conv → BN → ReLU → conv → BN, plus the (1 × 1-projected when widths differ) input, → ReLU."""

    def __init__(self, c_in: int, c_out: int, kernel: int, D: int) -> None:
        super().__init__()
        self.conv1 = sp.Conv(c_in, c_out, kernel, D=D)
        self.bn1 = sp.BatchNorm(c_out)
        self.conv2 = sp.Conv(c_out, c_out, kernel, D=D)
        self.bn2 = sp.BatchNorm(c_out)
        self.relu = sp.ReLU()
        self.project = None
        if c_in != c_out:
            self.project = nn.ModuleDict({"conv": sp.Conv(c_in, c_out, 1, D=D), "bn": sp.BatchNorm(c_out)})

    def forward(self, x: sp.SparseTensor) -> sp.SparseTensor:
        out = self.bn2(self.conv2(self.relu(self.bn1(self.conv1(x)))))
        skip = x if self.project is None else self.project["bn"](self.project["conv"](x))
        return self.relu(out.replace(out.feats + skip.feats))


class SparseUNet(nn.Module):
    """``forward(x: SparseTensor (N, in_channels)) -> SparseTensor (N, out_dim)`` on the same coordinates."""

    def __init__(self, cfg: UNetConfig = UNetConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        D, k, w = cfg.D, cfg.block_kernel, cfg.widths
        self.stem = ConvBNReLU(cfg.in_channels, cfg.init_dim, cfg.stem_kernel, 1, D)
        self.down = nn.ModuleList()
        self.enc = nn.ModuleList()
        c = cfg.init_dim
        skips = [c]
        for i in range(4):
            self.down.append(ConvBNReLU(c, c, 2, 2, D))
            self.enc.append(BasicBlock(c, w[i], k, D))
            c = w[i]
            skips.append(c)
        self.up = nn.ModuleList()
        self.dec = nn.ModuleList()
        for j in range(4):
            skip_c = skips[3 - j]
            self.up.append(UpBNReLU(c, w[4 + j], D))
            self.dec.append(BasicBlock(w[4 + j] + skip_c, w[4 + j], k, D))
            c = w[4 + j]
        self.final = sp.Conv(c, cfg.out_dim, 1, D=D, bias=True)

    def forward(self, x: sp.SparseTensor) -> sp.SparseTensor:
        out = self.stem(x)
        skips = [out]
        for down, enc in zip(self.down, self.enc, strict=True):
            out = enc(down(out))
            skips.append(out)
        skips.pop()  # the bottleneck is not a skip
        for up, dec in zip(self.up, self.dec, strict=True):
            skip = skips.pop()
            out = dec(sp.cat(up(out, skip), skip))
        return self.final(out)
