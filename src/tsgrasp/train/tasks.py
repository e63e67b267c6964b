"""What the trainer trains: a module whose ``forward(batch)`` returns loss terms, plus per-point scores.

Wrapping the network and its loss in one module lets DDP see a single forward; the trainer stays the same
for TSGrasp and Contact-GraspNet. ``--init-from NAME`` starts a task from a shipped model, converted to the
preset's network (a 1-frame net inflated to 4 frames or turned into coarse fusion, time taps dropped or added).
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from torch import Tensor, nn

from ..model.fusion import forward_window, to_own_frame
from ..model.losses import LossConfig, grasp_losses
from ..model.net import TSGraspConfig, TSGraspNet
from ..precision import autocast

log = logging.getLogger(__name__)


class TSGraspTask(nn.Module):
    def __init__(self, model_cfg: TSGraspConfig, loss_cfg: LossConfig) -> None:
        super().__init__()
        self.net = TSGraspNet(model_cfg)
        self.loss_cfg = loss_cfg
        self.dtype = torch.float32
        """bf16: the network runs in a bf16 autocast region (mixed precision; the trainer sets it)."""
        self.frame_dropout = 0.0
        """In training, the probability that each older frame of a window is left out (the trainer sets it from
        ``TrainConfig.frame_dropout``; :func:`drop_older_frames`)."""

    def outputs(self, batch: dict, keep: Tensor | None = None) -> dict[str, Tensor]:
        """Outputs ``(B, T, P, ...)``; ``keep (B, T)``: of the kept frames alone, zero at the others (4-D nets)."""
        points = batch["points"]
        # the heads return fp32, so the losses below (and their matmuls) run outside the autocast region
        with autocast(self.dtype, points.device):
            if self.net.cfg.coarse:
                return forward_window(self.net, *window_in_own_frames(points, batch["T_world_cams"]))
            return self.net(points, keep)

    def scored(self, batch: dict) -> dict:
        """The batch a loss compares outputs with: a coarse-fusion net predicts at the newest frame only."""
        if not self.net.cfg.coarse:
            return batch
        return {k: v[:, -1:] if k in PER_POINT_KEYS else v for k, v in batch.items()}

    def forward(self, batch: dict) -> dict[str, Tensor]:
        if self.training and self.frame_dropout > 0:
            keep = drop_older_frames(batch["points"].shape[:2], self.frame_dropout, batch["points"].device)
            out, target = self.outputs(batch, keep), without_frames(batch, keep)
        else:
            out, target = self.outputs(batch), self.scored(batch)
        return grasp_losses(target["points"], out, target, self.loss_cfg)

    @torch.no_grad()
    def point_scores(self, batch: dict) -> tuple[Tensor, Tensor]:
        """Confidences and labels ``(M,)`` of every real (non-padding) point the net predicts at."""
        conf, target = torch.sigmoid(self.outputs(batch)["logit"]), self.scored(batch)
        valid = target["point_valid"]
        return conf[valid], target["labels"][valid]


def drop_older_frames(shape: tuple[int, int], p: float, device: torch.device) -> Tensor:
    """``keep (B, T)`` bool for windows of ``shape = (B, T)``: each older frame kept with probability ``1 - p``,
    the newest always (the frame a stream predicts for)."""
    keep = torch.rand(shape, device=device) >= p
    keep[:, -1] = True
    return keep


def without_frames(batch: dict, keep: Tensor) -> dict:
    """``batch`` with the points of dropped frames (``keep (B, T)`` False) marked padding, so no loss reads them."""
    return {**batch, "point_valid": batch["point_valid"] & keep[:, :, None]}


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


def initialise_from(task: nn.Module, name: str, preset, weights_dir: Path | None = None) -> list[dict]:
    """Load shipped model ``name`` into ``task.net``, inflating a 1-frame TSGrasp net to the preset's frames.
    Returns the run's lineage (the stages before it, for a model card's budget)."""
    from ..model.fusion import from_single_frame
    from ..model.inflate import inflate, with_time_taps, without_time_taps
    from ..model.pretrained import load_pretrained, set_width_readout

    net = load_pretrained(name, weights_dir=weights_dir)
    record = getattr(net, "pretrained_record", {})
    lineage = [*record.get("lineage", []), {"name": name, "preset": record.get("preset"),
                                             "training": record.get("training", {})}]
    frames = getattr(preset.model, "frames", 1)
    if getattr(net.cfg, "frames", 1) == 1 and frames > 1 and getattr(preset.model, "coarse", False):
        net = from_single_frame(net, frames, preset.model.fusion_level)
    elif getattr(net.cfg, "frames", 1) == 1 and frames > 1 and hasattr(net.cfg, "unet"):
        net = inflate(net, frames, time_taps=preset.model.unet.time_taps)
    unet, wanted = getattr(net.cfg, "unet", None), getattr(getattr(preset.model, "unet", None), "time_taps", None)
    if unet is not None and unet.D == 4 and wanted is not None and unet.time_taps != wanted:
        if unet.time_taps:
            log.warning("init_from %s: dropping its time taps for preset %s (its outputs change)", name, preset.name)
            net = without_time_taps(net)
        else:  # the taps start at zero, as an inflated net's do: the same outputs
            net = with_time_taps(net)
    heads = getattr(preset.model, "heads", None)
    if heads is not None and hasattr(net.cfg, "heads"):
        # the width read-out is an inference choice, not a weight: a record exported before the preset's
        # read-out changed still trains on, and its continuation is exported with the preset's
        set_width_readout(net, heads.width_decode, heads.width_quantile)
    if net.cfg != preset.model:
        raise ValueError(f"init_from {name}: its model config {net.cfg} differs from preset {preset.name}'s "
                         f"{preset.model}")
    task.net.load_state_dict(net.state_dict())
    log.info("initialised from %s (%d frames)", name, frames)
    return lineage
