"""What the trainer trains: a module whose ``forward(batch)`` returns loss terms, plus per-point scores.

Wrapping the network and its loss in one module lets DDP see a single forward; the trainer stays the same
for TSGrasp and Contact-GraspNet.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..model.losses import LossConfig, grasp_losses
from ..model.net import TSGraspConfig, TSGraspNet
from ..precision import autocast


class TSGraspTask(nn.Module):
    def __init__(self, model_cfg: TSGraspConfig, loss_cfg: LossConfig) -> None:
        super().__init__()
        self.net = TSGraspNet(model_cfg)
        self.loss_cfg = loss_cfg
        self.dtype = torch.float32
        """bf16: the network runs in a bf16 autocast region (mixed precision; the trainer sets it)."""

    def outputs(self, points: Tensor) -> dict[str, Tensor]:
        # the heads return fp32, so the losses below (and their matmuls) run outside the autocast region
        with autocast(self.dtype, points.device):
            return self.net(points)

    def forward(self, batch: dict) -> dict[str, Tensor]:
        out = self.outputs(batch["points"])
        return grasp_losses(batch["points"], out, batch, self.loss_cfg)

    @torch.no_grad()
    def point_scores(self, batch: dict) -> tuple[Tensor, Tensor]:
        """Confidences and labels ``(M,)`` of every real (non-padding) point of the batch."""
        conf = torch.sigmoid(self.outputs(batch["points"])["logit"])
        valid = batch["point_valid"]
        return conf[valid], batch["labels"][valid]


def build_task(model_cfg: object, loss_cfg: LossConfig) -> nn.Module:
    if isinstance(model_cfg, TSGraspConfig):
        return TSGraspTask(model_cfg, loss_cfg)
    from ..model.cgn import CGNConfig, CGNTask

    if isinstance(model_cfg, CGNConfig):
        return CGNTask(model_cfg, loss_cfg)
    raise ValueError(f"no task for model config {type(model_cfg).__name__}")
