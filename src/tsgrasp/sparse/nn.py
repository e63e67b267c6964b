"""``torch.nn``-style modules over :class:`SparseTensor` (each maps a tensor to a tensor on the same sites,
except strided/transposed convolutions), plus skip concatenation and global pooling.

Initialisation: ``Conv`` weights ``(K, C_in, C_out)`` are Kaiming-normal with ``fan_out = K·C_out`` (ReLU gain),
as in ``torch.nn.init.kaiming_normal_(mode="fan_out")``. ``ConvTranspose`` uses ``fan = K·C_in / stride**D``,
the number of (offset, input channel) terms that reach one output site of a full grid, so its forward pass
preserves the activation scale (a 2-kernel, stride-2 transpose gives each fine site exactly one coarse input).
"""

from __future__ import annotations

import logging
import math
from typing import Literal

import torch
from torch import Tensor, nn

from .conv import conv, conv_transpose
from .kmap import time_tap_mask
from .tensor import SparseTensor

log = logging.getLogger(__name__)


class _ConvBase(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int, D: int, bias: bool):
        super().__init__()
        if D not in (3, 4):
            raise ValueError(f"D: expected 3 or 4, got {D}")
        if kernel_size < 1 or stride < 1:
            raise ValueError(f"kernel_size and stride: expected >= 1, got {kernel_size} and {stride}")
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel_size, self.stride, self.D = kernel_size, stride, D
        self.weight = nn.Parameter(torch.empty(kernel_size**D, in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        self.reset_parameters()

    def _fan(self) -> float:
        raise NotImplementedError

    def reset_parameters(self) -> None:
        """Kaiming-normal weights (ReLU gain, fan from :meth:`_fan`), zero bias."""
        with torch.no_grad():
            self.weight.normal_(0.0, math.sqrt(2.0 / self._fan()))
            if self.bias is not None:
                self.bias.zero_()

    def _check(self, x: SparseTensor) -> None:
        if x.D != self.D or x.feats.shape[1] != self.in_channels:
            raise ValueError(
                f"{type(self).__name__}: expected D={self.D} with {self.in_channels} channels, "
                f"got D={x.D} with {x.feats.shape[1]}"
            )

    def extra_repr(self) -> str:
        s = f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, stride={self.stride}"
        return s + f", D={self.D}, bias={self.bias is not None}"


class Conv(_ConvBase):
    """Sparse convolution: submanifold for ``stride == 1``, else strided onto ``unique(floor(c / stride))``.

    ``time_taps=False`` (4-D submanifold only): the kernel reads only the offsets with ``d_t = 0``, so each
    frame is convolved on its own; the weight keeps all ``kernel_size**4`` offsets (the same state dict), and
    the others are never read.
    """

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1, D: int = 4, bias: bool = False,
        time_taps: bool = True,
    ) -> None:
        super().__init__(in_channels, out_channels, kernel_size, stride, D, bias)
        if not time_taps and (D != 4 or stride != 1):
            raise ValueError(f"time_taps=False: expected a 4-D submanifold convolution, got D={D}, stride={stride}")
        self.time_taps = time_taps
        if not time_taps:
            self.reset_parameters()

    def reset_parameters(self) -> None:
        """Kaiming-normal over the offsets the kernel reads; without time taps the others are zero."""
        super().reset_parameters()
        if not getattr(self, "time_taps", True):  # the base class initialises before time_taps is set
            with torch.no_grad():
                self.weight[time_tap_mask(self.kernel_size)] = 0

    def extra_repr(self) -> str:
        return super().extra_repr() + ("" if self.time_taps else ", time_taps=False")

    def _fan(self) -> float:
        read = self.kernel_size ** (self.D - (0 if getattr(self, "time_taps", True) else 1))
        return read * self.out_channels

    def forward(self, x: SparseTensor) -> SparseTensor:
        self._check(x)
        return conv(x, self.weight, self.kernel_size, self.stride, self.bias, self.time_taps)


class ConvTranspose(_ConvBase):
    """Transposed convolution from a coarse tensor onto the sites of a finer ``target`` (the skip tensor)."""

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 2, D: int = 4, bias: bool = False
    ) -> None:
        super().__init__(in_channels, out_channels, kernel_size, stride, D, bias)

    def _fan(self) -> float:
        return max(1.0, self.kernel_size**self.D * self.in_channels / self.stride**self.D)

    def forward(self, x: SparseTensor, target: SparseTensor) -> SparseTensor:
        self._check(x)
        return conv_transpose(x, self.weight, self.kernel_size, self.stride, target, self.bias)


class BatchNorm(nn.BatchNorm1d):
    """``BatchNorm1d`` over the feature rows of a sparse tensor (statistics over all active sites)."""

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        if len(x) == 0:
            return x
        return x.replace(super().forward(x.feats))


class ReLU(nn.ReLU):
    """Element-wise ReLU of the features."""

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        return x.replace(super().forward(x.feats))


class Dropout(nn.Dropout):
    """Element-wise dropout of the features."""

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        return x.replace(super().forward(x.feats))


def cat(*tensors: SparseTensor) -> SparseTensor:
    """Concatenate features of tensors on the same sites (a U-Net skip): ``(N, ΣC)``."""
    if not tensors:
        raise ValueError("cat: expected at least one tensor")
    first = tensors[0]
    for t in tensors[1:]:
        same = t.cache is first.cache or (t.stride == first.stride and torch.equal(t.coords, first.coords))
        if not same:
            raise ValueError(
                f"cat: expected tensors on the same coordinates, got {len(first)} rows at stride {first.stride} "
                f"and {len(t)} rows at stride {t.stride} (or rows in another order)"
            )
    return first.replace(torch.cat([t.feats for t in tensors], 1))


def global_pool(x: SparseTensor, mode: Literal["mean", "max"] = "mean", batch_size: int | None = None) -> Tensor:
    """Per-batch pooled features ``(B, C)``; batches without sites give zeros. ``B`` defaults to ``1 + max b``."""
    if mode not in ("mean", "max"):
        raise ValueError(f"mode: expected 'mean' or 'max', got {mode!r}")
    B = x.batch_size() if batch_size is None else batch_size
    index = x.coords[:, 0]
    out = x.feats.new_zeros((B, x.feats.shape[1]))
    if mode == "max":
        return out.scatter_reduce(0, index[:, None].expand_as(x.feats), x.feats, "amax", include_self=False)
    count = torch.bincount(index, minlength=B).clamp_(min=1).to(x.feats.dtype)
    return out.index_add(0, index, x.feats) / count[:, None]
