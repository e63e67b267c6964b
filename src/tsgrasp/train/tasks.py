"""What the trainer trains: a module whose ``forward(batch)`` returns loss terms, plus per-point scores.

Wrapping the network and its loss in one module lets DDP see a single forward; the trainer stays the same
for TSGrasp and Contact-GraspNet.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..model.fusion import forward_window, to_own_frame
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

    def outputs(self, batch: dict) -> dict[str, Tensor]:
        points = batch["points"]
        # the heads return fp32, so the losses below (and their matmuls) run outside the autocast region
        with autocast(self.dtype, points.device):
            if self.net.cfg.coarse:
                return forward_window(self.net, *window_in_own_frames(points, batch["T_world_cams"]))
            return self.net(points)

    def scored(self, batch: dict) -> dict:
        """The batch a loss compares outputs with: a coarse-fusion net predicts at the newest frame only."""
        if not self.net.cfg.coarse:
            return batch
        return {k: v[:, -1:] if k in PER_POINT_KEYS else v for k, v in batch.items()}

    def forward(self, batch: dict) -> dict[str, Tensor]:
        out, target = self.outputs(batch), self.scored(batch)
        return grasp_losses(target["points"], out, target, self.loss_cfg)

    @torch.no_grad()
    def point_scores(self, batch: dict) -> tuple[Tensor, Tensor]:
        """Confidences and labels ``(M,)`` of every real (non-padding) point the net predicts at."""
        conf, target = torch.sigmoid(self.outputs(batch)["logit"]), self.scored(batch)
        valid = target["point_valid"]
        return conf[valid], target["labels"][valid]


PER_POINT_KEYS = ("points", "point_valid", "labels", "grasp_index", "width")
"""Batch fields shaped ``(B, T, P)`` (points ``(B, T, P, 3)``)."""


def window_in_own_frames(points: Tensor, T_world_cams: Tensor) -> tuple[Tensor, Tensor]:
    """Windows ``(B, T, P, 3)`` given in the newest camera frame, each frame back in its own camera frame, and
    ``T_latest (B, T, 4, 4)`` (``inv(T_world_latest) @ T_world_i``, float64)."""
    T_world = T_world_cams.double()
    T_latest = torch.linalg.inv(T_world[:, -1:]) @ T_world
    own = to_own_frame(points, T_latest)
    own[:, -1] = points[:, -1]  # the newest is its own frame: not round-tripped through its ≈ I pose
    return own, T_latest


def build_task(model_cfg: object, loss_cfg: LossConfig) -> nn.Module:
    if isinstance(model_cfg, TSGraspConfig):
        return TSGraspTask(model_cfg, loss_cfg)
    from ..model.cgn import CGNConfig, CGNTask

    if isinstance(model_cfg, CGNConfig):
        return CGNTask(model_cfg, loss_cfg)
    raise ValueError(f"no task for model config {type(model_cfg).__name__}")
