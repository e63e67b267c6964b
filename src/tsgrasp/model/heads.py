"""Per-point grasp heads and the width representation (binned as in Contact-GraspNet, or regressed)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn
from torch.autograd.function import once_differentiable

from ..geometry import PANDA_MAX_WIDTH

#: Contact-GraspNet's width bin edges (10 bins up to the 0.08 m opening), metres.
WIDTH_BIN_EDGES = (0.0, 0.00794435329, 0.0158887021, 0.0238330509, 0.0317773996, 0.0397217484,
                   0.0476660972, 0.055610446, 0.0635547948, 0.0714991435, 0.08)
#: Per-bin loss weights of Contact-GraspNet (they up-weight the rare wide grasps).
WIDTH_BIN_WEIGHTS = (0.16652107, 0.21488856, 0.37031708, 0.55618503, 0.75124664, 0.93943357, 1.07824539,
                     1.19423112, 1.55731375, 3.17161779)


@dataclass(frozen=True)
class HeadConfig:
    """Per-point heads on the backbone features."""

    in_dim: int = 128
    """Feature width from the backbone."""
    hidden: int = 128
    """Hidden width of every head."""
    width_mode: Literal["binned", "regression"] = "binned"
    """Width as 10 CGN bins (the paper's wording) or one regressed value with MSE (the original code)."""
    width_decode: Literal["upper", "centre", "quantile"] = "quantile"
    """Binned width read as the most likely bin's upper edge (the narrowest opening that clears every object
    width in the bin), its centre (Contact-GraspNet's; it opens ~4 mm too narrow for objects at the top of
    the first bin, which most thin-object grasps are), or ``quantile``: the upper edge of the first bin
    where the predicted distribution's cumulative probability reaches ``width_quantile``, an opening that
    clears the object with that probability when the most likely bin is one too narrow (the default since
    2026-12-22, chosen on validation scenes: ``reports/width-quantile``)."""
    width_quantile: float = 0.8
    """The cumulative probability of ``width_decode="quantile"``; unused otherwise. 0.8 was the smallest that
    left <= 10 % of the shipped TSGrasp models' selected positive grasps narrower than the object on validation
    scenes (23 % with upper edges)."""
    conf_dropout: float = 0.5
    """Dropout before the confidence output."""
    dir_dropout: float = 0.3
    """Dropout before the direction and width outputs."""

    def __post_init__(self) -> None:
        if self.width_mode not in ("binned", "regression"):
            raise ValueError(f"width_mode must be 'binned' or 'regression', got {self.width_mode!r}")
        if self.width_decode not in ("upper", "centre", "quantile"):
            raise ValueError(f"width_decode must be 'upper', 'centre' or 'quantile', got {self.width_decode!r}")
        if not 0 < self.width_quantile < 1:
            raise ValueError(f"width_quantile must be in (0, 1), got {self.width_quantile}")
        for name in ("conf_dropout", "dir_dropout"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}")

    @property
    def width_outputs(self) -> int:
        return len(WIDTH_BIN_WEIGHTS) if self.width_mode == "binned" else 1


class _DropMask(torch.autograd.Function):
    """Inverted dropout whose mask compares float32 uniforms with ``p``: the same Bernoulli(p) keep mask as
    ``nn.Dropout`` (to float32's 2^-24), drawn in half the time on CPU. The uniforms become the mask in place
    (1 / (1 - p) where kept, 0 where dropped), so forward and backward are one product each: a bool mask and
    ``masked_fill`` took 3x as long per pass. The price is the memory kept for backward: 4 bytes a value,
    against 1 for ``nn.Dropout``'s bool mask."""

    @staticmethod
    def forward(ctx, x: Tensor, p: float) -> Tensor:  # type: ignore[override]
        # float32 uniforms even for a bf16 x: bf16's 8-bit mantissa would put p on a coarse grid
        keep = torch.rand(x.shape, dtype=torch.float32, device=x.device).ge_(p).mul_(1.0 / (1.0 - p))
        ctx.save_for_backward(keep)
        return (x * keep).to(x.dtype)  # a bf16 x: scaled in fp32, rounded once

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: Tensor) -> tuple[Tensor, None]:  # type: ignore[override]
        (keep,) = ctx.saved_tensors
        return (grad * keep).to(grad.dtype), None


class MaskDropout(nn.Dropout):
    """``nn.Dropout`` with the mask drawn from float32 uniforms on CPU. Torch's CPU ``bernoulli_`` took 17-21 % of
    a ``tsgrasp-4-cpu`` training step (the heads' dropout over every point of the batch); with this one the step
    took 0.89-0.91x as long, ``tsgrasp-1-cpu``'s 0.79-0.90x, ``cgn-cpu``'s the same (its heads see 8 192 points a
    frame; reports/measurements.md, 2026-12-25). Elsewhere (GPUs) and in eval mode it is ``nn.Dropout``."""

    def forward(self, x: Tensor) -> Tensor:
        if not self.training or x.device.type != "cpu" or not 0 < self.p < 1 or self.inplace:
            return super().forward(x)
        return _DropMask.apply(x, self.p)


class Head(nn.Sequential):
    """Linear → ReLU → BatchNorm → Dropout → Linear (ReLU before BN, as the original heads do; BN normalises
    over all points of all frames in the batch).

    In eval mode the batch norm is an affine map, folded into the last linear layer, and both products take
    their weights as contiguous ``(in, out)`` matrices: MKL's fp32 GEMM of ``(45000, 64) @ (64, 64)`` ran ~2x
    faster with that operand than with the transposed view ``nn.Linear`` passes (benchmarks/model.py, heads
    section). The same function in exact arithmetic; floats differ by rounding (tests/model/test_heads.py).
    """

    def __init__(self, c_in: int, hidden: int, c_out: int, dropout: float) -> None:
        super().__init__(nn.Linear(c_in, hidden), nn.ReLU(), nn.BatchNorm1d(hidden), MaskDropout(dropout),
                         nn.Linear(hidden, c_out))
        self.fold = True
        """False: eval mode runs the layers one by one too (the benchmark's reference)."""

    def forward(self, x: Tensor) -> Tensor:
        if self.training or not self.fold:
            return super().forward(x)
        first, bn, last = self[0], self[2], self[4]
        scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)  # BN(z) = z * scale + shift
        shift = bn.bias - bn.running_mean * scale
        w_last = last.weight.t() * scale[:, None]
        h = torch.addmm(first.bias, x, first.weight.t().contiguous()).relu_()
        return torch.addmm(last.bias + shift @ last.weight.t(), h, w_last.contiguous())


def head(c_in: int, hidden: int, c_out: int, dropout: float) -> Head:
    return Head(c_in, hidden, c_out, dropout)


def width_bin_values(decode: str = "centre") -> Tensor:
    """Width decoded from each bin: its upper edge (``upper`` and ``quantile``; the last bin: the gripper's
    full opening) or its centre (the last bin mapped to 0.075 m, CGN's clipped maximum)."""
    edges = torch.tensor(WIDTH_BIN_EDGES)
    if decode in ("upper", "quantile"):
        upper = edges[1:].clone()
        upper[-1] = PANDA_MAX_WIDTH
        return upper
    centres = (edges[1:] + edges[:-1]) / 2
    centres[-1] = PANDA_MAX_WIDTH - 0.005
    return centres


def width_to_bin(width: Tensor) -> Tensor:
    """Bin index of each width (widths ≥ 0.08 go to the last bin)."""
    edges = torch.tensor(WIDTH_BIN_EDGES[1:-1], device=width.device, dtype=width.dtype)
    return torch.bucketize(width, edges, right=True)


def quantile_bin(logits: Tensor, q: float) -> Tensor:
    """``(M,)`` the first bin of each row of ``logits (M, bins)`` where the softmax's cumulative sum reaches
    ``q`` (the last bin if rounding keeps it below)."""
    cdf = torch.softmax(logits, dim=-1).cumsum(-1)
    return (cdf < q).sum(-1).clamp_max(logits.shape[-1] - 1)


def full_precision(x: Tensor) -> Tensor:
    """bf16/fp16 outputs (the linear layers' under a bf16 autocast) as fp32, so that normalisation, the
    Gram-Schmidt step, the grasp frame and the losses are not computed with 8-bit mantissas."""
    return x.float() if x.dtype in (torch.bfloat16, torch.float16) else x


class GraspHeads(nn.Module):
    """``forward(feats (M, in_dim))`` → dict of per-point ``logit (M,)``, ``baseline (M, 3)`` (unit),
    ``approach (M, 3)`` (unit, ⟂ baseline), ``width (M,)`` metres and, when binned, ``width_logits (M, 10)``.
    """

    def __init__(self, cfg: HeadConfig = HeadConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.conf = head(cfg.in_dim, cfg.hidden, 1, cfg.conf_dropout)
        self.baseline = head(cfg.in_dim, cfg.hidden, 3, cfg.dir_dropout)
        self.approach = head(cfg.in_dim, cfg.hidden, 3, cfg.dir_dropout)
        self.width = head(cfg.in_dim, cfg.hidden, cfg.width_outputs, cfg.dir_dropout)
        self.register_buffer("bin_values", width_bin_values(cfg.width_decode), persistent=False)
        self.temperature = 1.0
        """Confidence logits are divided by this (fitted on validation data and shipped with the weights,
        ``eval.calibration``); 1 while training."""

    def forward(self, feats: Tensor) -> dict[str, Tensor]:
        return {"logit": self.logit(feats), **self.geometry(feats)}

    def set_width_readout(self, decode: str | None = None, quantile: float | None = None) -> None:
        """Read binned widths another way (``HeadConfig.width_decode`` / ``width_quantile``; None keeps the
        current setting), e.g. ``"upper"`` for the mode's upper edge where wide openings would touch clutter.
        The weights are untouched; validated like the config."""
        cfg = dataclasses.replace(self.cfg, width_decode=decode or self.cfg.width_decode,
                                  width_quantile=self.cfg.width_quantile if quantile is None else quantile)
        self.cfg = cfg
        self.bin_values = width_bin_values(cfg.width_decode).to(self.bin_values.device)

    def logit(self, feats: Tensor) -> Tensor:
        """Confidence logits ``(M,)``, temperature applied."""
        return full_precision(self.conf(feats)[:, 0]) / self.temperature

    def geometry(self, feats: Tensor) -> dict[str, Tensor]:
        """``baseline``, ``approach``, ``width`` (and ``width_logits`` when binned) of each row."""
        b = nn.functional.normalize(full_precision(self.baseline(feats)), dim=-1)
        a_raw = full_precision(self.approach(feats))
        a = nn.functional.normalize(a_raw - (a_raw * b).sum(-1, keepdim=True) * b, dim=-1)
        out = {"baseline": b, "approach": a}
        w = full_precision(self.width(feats))
        if self.cfg.width_mode == "binned":
            out["width_logits"] = w
            k = quantile_bin(w, self.cfg.width_quantile) if self.cfg.width_decode == "quantile" else w.argmax(-1)
            out["width"] = self.bin_values[k]
        else:
            out["width"] = torch.relu(w[:, 0])
        return out


def heads_where_confident(heads: GraspHeads, feats: Tensor, min_conf: float | None = None) -> dict[str, Tensor]:
    """``heads(feats)`` with the geometry heads run only on the rows whose confidence reaches ``min_conf``
    (None or <= 0: every row); the other rows' geometry is NaN. Why: a stream keeps only grasps above its
    threshold, usually a few thousand of ~40 000 voxels, and three of the four heads are geometry. Exact for
    the rows it computes (the heads are per row), so the grasps selected above ``min_conf`` do not change."""
    logit = heads.logit(feats)
    if min_conf is None or min_conf <= 0:
        return {"logit": logit, **heads.geometry(feats)}
    rows = (torch.sigmoid(logit) >= min_conf).nonzero()[:, 0]
    out = {"logit": logit}
    for k, v in heads.geometry(feats[rows]).items():
        full = v.new_full((len(feats), *v.shape[1:]), float("nan"))
        full[rows] = v
        out[k] = full
    return out
