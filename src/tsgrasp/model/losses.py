"""TSGrasp / Contact-GraspNet losses: total = α·BCE + β·ADD-S + γ·width (α = 1, β = 10, γ = 1).

Every positive point is matched to the GT grasp owning its nearest contact (``grasp_index`` from the labels:
the paper's definition; the original code instead matched by nearest control-point centroid, which ignores
orientation). All terms are averaged over every frame of the window.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor
from torch.nn import functional as F

from ..geometry import control_points, grasp_from_contact
from .heads import WIDTH_BIN_WEIGHTS, width_to_bin


@dataclass(frozen=True)
class LossConfig:
    """Loss weights and options."""

    bce_weight: float = 1.0
    """α."""
    adds_weight: float = 10.0
    """β."""
    width_weight: float = 1.0
    """γ."""
    bce_top_fraction: float = 1.0
    """Keep the hardest fraction of per-point BCE terms (1.0 = plain mean, as the paper's configs)."""
    adds_normalize: Literal["positives", "points"] = "points"
    """Divide the confidence-weighted ADD-S sum by all points (the original TSGrasp and CGN) or by the number of
    positives. "points" keeps the ADD-S pull on a positive's confidence comparable to its BCE push; with
    "positives" ADD-S outweighs BCE ~50x at a 2 % positive rate and drives every confidence down."""

    def __post_init__(self) -> None:
        for name in ("bce_weight", "adds_weight", "width_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.bce_top_fraction <= 1:
            raise ValueError(f"bce_top_fraction must be in (0, 1], got {self.bce_top_fraction}")
        if self.adds_normalize not in ("positives", "points"):
            raise ValueError(f"adds_normalize must be 'positives' or 'points', got {self.adds_normalize!r}")


def bce_loss(logit: Tensor, label: Tensor, top_fraction: float) -> Tensor:
    per_point = F.binary_cross_entropy_with_logits(logit, label.to(logit.dtype), reduction="none").reshape(-1)
    if top_fraction < 1.0:
        per_point = per_point.topk(max(1, int(per_point.numel() * top_fraction))).values
    return per_point.mean()


def adds_distance(T_pred: Tensor, T_gt: Tensor) -> Tensor:
    """Symmetric ADD-S: ``min`` over the finger swap of the Frobenius norm of the 5 × 3 control-point gap."""
    pred = control_points(T_pred)
    gt, gt_sym = control_points(T_gt), control_points(T_gt, symmetric=True)
    d = torch.linalg.norm((pred - gt).flatten(-2), dim=-1)
    d_sym = torch.linalg.norm((pred - gt_sym).flatten(-2), dim=-1)
    return torch.minimum(d, d_sym)


def width_loss(out: dict[str, Tensor], width_label: Tensor, positive: Tensor) -> Tensor:
    if positive.sum() == 0:
        return out["width"].sum() * 0.0
    if "width_logits" in out:
        logits = out["width_logits"][positive]
        target = F.one_hot(width_to_bin(width_label[positive]), logits.shape[-1]).to(logits.dtype)
        weights = torch.as_tensor(WIDTH_BIN_WEIGHTS, dtype=logits.dtype, device=logits.device)
        per_bin = F.binary_cross_entropy_with_logits(logits, target, reduction="none") * weights
        return per_bin.mean(-1).mean()
    return F.mse_loss(out["width"][positive], width_label[positive])


def adds_loss(points: Tensor, out: dict[str, Tensor], batch: dict, positive: Tensor,
              normalize: str) -> Tensor:
    """Confidence-weighted ADD-S of positive points against their matched GT grasps."""
    conf = torch.sigmoid(out["logit"])
    total = conf.sum() * 0.0
    n_pos = 0
    for b, gt in enumerate(batch["grasps"]):
        mask = positive[b]
        if mask.sum() == 0 or len(gt) == 0:
            continue
        width = out["width"][b][mask]  # argmax of bins: no gradient; regressed: trained by ADD-S as well
        T_pred = grasp_from_contact(points[b][mask], out["baseline"][b][mask], out["approach"][b][mask], width)
        T_gt = gt.to(points.device, points.dtype)[batch["grasp_index"][b][mask]]
        total = total + (conf[b][mask] * adds_distance(T_pred, T_gt)).sum()
        n_pos += int(mask.sum())
    denom = max(n_pos, 1) if normalize == "positives" else positive.numel()
    return total / denom


def grasp_losses(points: Tensor, out: dict[str, Tensor], batch: dict,
                 cfg: LossConfig = LossConfig()) -> dict[str, Tensor]:
    """Loss terms and their weighted ``total`` for outputs of shape ``(B, T, P, ...)``.

    ``batch`` holds ``labels``, ``grasp_index``, ``width`` ``(B, T, P)`` and per-example ``grasps`` lists;
    padding rows (``point_valid`` False) are ignored when present.
    """
    positive = batch["labels"].bool()
    valid = batch.get("point_valid")
    if valid is not None:
        positive = positive & valid
        bce = bce_loss(out["logit"][valid], batch["labels"][valid], cfg.bce_top_fraction)
    else:
        bce = bce_loss(out["logit"], batch["labels"], cfg.bce_top_fraction)
    adds = adds_loss(points, out, batch, positive, cfg.adds_normalize)
    width = width_loss(out, batch["width"].to(out["width"].dtype), positive)
    total = cfg.bce_weight * bce + cfg.adds_weight * adds + cfg.width_weight * width
    return {"total": total, "bce": bce, "adds": adds, "width": width}
