"""Contact-GraspNet (CGN) in PyTorch: PointNet++ MSG backbone, the same grasp heads and losses as TSGrasp.

The pipeline follows CGN's inference: crop to a z range, resample to ``num_points``, centre on the mean,
predict at the first-level FPS points, decode with ``t = p + (w/2)·b − d·a`` and add the mean back. Heads and
losses are shared with TSGrasp (``heads.py``, ``losses.py``); CGN's own settings are top-k BCE over the
hardest 25 % of points (its 512 of 2048) and binned widths.

``z_range`` defaults to 0.2–3.0 m, not CGN's 0.2–1.8 m: our scenes are filmed from 1.5–2.5 m (paper Eq. 7),
and CGN's range would cut most of the table away.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor, nn

from ..geometry import grasp_from_contact
from ..precision import autocast
from .heads import GraspHeads, HeadConfig
from .losses import LossConfig, grasp_losses
from .point_ops import farthest_point_sample
from .pointnet2 import PointNet2MSG, PointNet2MSGConfig


@dataclass(frozen=True)
class CGNConfig:
    """Contact-GraspNet model and pre-processing."""

    backbone: PointNet2MSGConfig = field(default_factory=PointNet2MSGConfig)
    heads: HeadConfig = field(default_factory=HeadConfig)
    z_range: tuple[float, float] = (0.2, 3.0)
    """Camera-frame depth range kept before resampling, metres."""
    frames: int = 1
    """CGN sees one frame."""

    def __post_init__(self) -> None:
        if self.frames != 1:
            raise ValueError(f"Contact-GraspNet is single-frame, got frames={self.frames}")
        if self.heads.in_dim != self.backbone.out_channels:
            raise ValueError(f"heads.in_dim {self.heads.in_dim} != backbone out {self.backbone.out_channels}")
        if not 0 <= self.z_range[0] < self.z_range[1]:
            raise ValueError(f"z_range must be (near, far) with 0 <= near < far, got {self.z_range}")

    @classmethod
    def cpu(cls) -> CGNConfig:
        """CPU-sized CGN: 8192 points in, predictions at 1024 points, halved PointNet++ widths."""
        bb = PointNet2MSGConfig.cpu()
        bb = PointNet2MSGConfig(num_points=8192, n_centres=(1024, 256, 64), radii=bb.radii, n_samples=bb.n_samples,
                                sa_mlps=bb.sa_mlps, global_mlp=bb.global_mlp, fp_mlps=bb.fp_mlps)
        return cls(backbone=bb)


def resample(points: Tensor, n: int, generator: torch.Generator | None = None) -> Tensor:
    """Indices ``(n,)`` of ``points (P, 3)``: a random subset, or all plus random repeats when ``P < n``."""
    P = len(points)
    if P >= n:
        return torch.randperm(P, generator=generator, device=points.device)[:n]
    extra = torch.randint(P, (n - P,), generator=generator, device=points.device)
    return torch.cat([torch.arange(P, device=points.device), extra])


def nearest_index(query: Tensor, points: Tensor, chunk: int = 1024) -> Tensor:
    """For each ``query (Q, 3)`` the index of the nearest of ``points (P, 3)`` (chunked exact search)."""
    # exact differences, not the matmul expansion, whose float32 error (~0.1 mm at 1 m) can pick the wrong row
    out = [torch.cdist(query[i : i + chunk], points, compute_mode="donot_use_mm_for_euclid_dist").argmin(1)
           for i in range(0, len(query), chunk)]
    return torch.cat(out) if out else torch.zeros(0, dtype=torch.long, device=query.device)


class ContactGraspNet(nn.Module):
    """``forward(points (B, N, 3))`` of already-resampled, camera-frame clouds →
    ``(xyz (B, S, 3), outputs of shape (B, S, ...))`` at the ``S = n_centres[0]`` prediction points."""

    def __init__(self, cfg: CGNConfig = CGNConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = PointNet2MSG(cfg.backbone)
        self.heads = GraspHeads(cfg.heads)

    def forward(self, points: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
        mean = points.mean(1, keepdim=True)
        xyz, feats = self.backbone(points - mean)
        B, S = xyz.shape[:2]
        out = self.heads(feats.transpose(1, 2).reshape(B * S, -1))
        return xyz + mean, {k: v.reshape(B, S, *v.shape[1:]) for k, v in out.items()}

    def preprocess(self, points_cam: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """CGN's input of one cloud ``(P, 3)``: z-range crop and resampling to ``num_points`` → ``(N, 3)``."""
        z = points_cam[:, 2]
        kept = points_cam[(z > self.cfg.z_range[0]) & (z < self.cfg.z_range[1])]
        if len(kept) == 0:
            raise ValueError(f"no points within z_range {self.cfg.z_range}")
        return kept[resample(kept, self.cfg.backbone.num_points, generator)]

    @torch.no_grad()
    def predict(self, points_cam: Tensor, generator: torch.Generator | None = None,
                select: bool = True, dtype: torch.dtype = torch.float32) -> dict[str, Tensor]:
        """Grasps for one camera-frame cloud ``(P, 3)``: ``points (S, 3)``, ``poses (S, 4, 4)``, ``conf (S,)``,
        ``width (S,)`` in the camera frame, at CGN's prediction points, and (``select``) ``selected``: the
        indices CGN's own selection keeps (``select_grasps_cgn``). Callers that select grasps themselves pass
        ``select=False`` so no farthest-point sampling is spent on a result they drop. ``dtype`` bf16 runs the
        network (not the pre-processing or the grasp geometry) in a bf16 autocast region (:mod:`tsgrasp.precision`)."""
        cloud = self.preprocess(points_cam, generator)[None]
        with autocast(dtype, cloud.device):
            xyz, out = self(cloud)
        out = {k: v[0] for k, v in out.items()}
        poses = grasp_from_contact(xyz[0], out["baseline"], out["approach"], out["width"])
        conf = torch.sigmoid(out["logit"])
        result = {"points": xyz[0], "poses": poses, "conf": conf, "width": out["width"]}
        if select:
            result["selected"] = select_grasps_cgn(xyz[0], conf)
        return result


def select_grasps_cgn(points: Tensor, conf: Tensor, first_thresh: float = 0.23, second_thresh: float = 0.19,
                      max_fps: int = 150, max_total: int = 200) -> Tensor:
    """CGN's grasp selection: farthest-point sample up to ``max_fps`` contacts above ``first_thresh``, then
    top up with the most confident remaining ones above ``second_thresh`` to ``max_total``. Returns indices."""
    strong = torch.nonzero(conf > first_thresh)[:, 0]
    chosen = strong
    if len(strong) > max_fps:
        chosen = strong[farthest_point_sample(points[strong][None], max_fps)[0]]
    rest = torch.nonzero(conf > second_thresh)[:, 0]
    rest = rest[~torch.isin(rest, chosen)]
    rest = rest[conf[rest].argsort(descending=True)][: max(0, max_total - len(chosen))]
    return torch.cat([chosen, rest])


class CGNTask(nn.Module):
    """Training wrapper: single frames of the shared data set, labels read at the prediction points."""

    def __init__(self, cfg: CGNConfig, loss_cfg: LossConfig) -> None:
        super().__init__()
        self.net = ContactGraspNet(cfg)
        self.loss_cfg = loss_cfg
        self.dtype = torch.float32
        """bf16: the network runs in a bf16 autocast region (mixed precision; the trainer sets it)."""

    def gather_inputs(self, batch: dict) -> tuple[Tensor, dict]:
        """Resampled clouds ``(B', N, 3)`` (the newest frame of each example) and their labels.

        An example whose newest frame has no point within ``z_range`` (e.g. a close wrist view that the
        workspace crop emptied) is left out, so ``B' <= B``; resampling it would have drawn from nothing.
        """
        pts, lab, gidx, width, grasps = [], [], [], [], []
        for b in range(len(batch["points"])):
            cloud = batch["points"][b, -1][batch["point_valid"][b, -1]]
            z = cloud[:, 2]
            keep = torch.nonzero((z > self.net.cfg.z_range[0]) & (z < self.net.cfg.z_range[1]))[:, 0]
            if len(keep) == 0:
                continue
            idx = keep[resample(cloud[keep], self.net.cfg.backbone.num_points)]
            valid = torch.nonzero(batch["point_valid"][b, -1])[:, 0][idx]
            pts.append(cloud[idx])
            lab.append(batch["labels"][b, -1, valid])
            gidx.append(batch["grasp_index"][b, -1, valid])
            width.append(batch["width"][b, -1, valid])
            grasps.append(batch["grasps"][b])
        if not pts:
            n = self.net.cfg.backbone.num_points
            dev = batch["points"].device
            return batch["points"].new_zeros(0, n, 3), {
                "labels": torch.zeros(0, n, dtype=torch.bool, device=dev),
                "grasp_index": torch.zeros(0, n, dtype=torch.long, device=dev),
                "width": batch["points"].new_zeros(0, n), "grasps": []}
        return torch.stack(pts), {"labels": torch.stack(lab), "grasp_index": torch.stack(gidx),
                                  "width": torch.stack(width), "grasps": grasps}

    def _predict_with_labels(self, batch: dict) -> tuple[Tensor, dict, dict] | None:
        """Prediction points, outputs and the labels at those points; None if no example has a point."""
        points, labels = self.gather_inputs(batch)
        if len(points) == 0:
            return None
        with autocast(self.dtype, points.device):
            xyz, out = self.net(points)
        # prediction points are FPS picks of the input cloud: find which input row each one is
        rows = torch.stack([nearest_index(xyz[b], points[b]) for b in range(len(points))])
        sub = {k: torch.gather(v, 1, rows) for k, v in labels.items() if k != "grasps"}
        sub["grasps"] = labels["grasps"]
        return xyz, out, sub

    def forward(self, batch: dict) -> dict[str, Tensor]:
        predicted = self._predict_with_labels(batch)
        if predicted is None:
            # nothing to learn from: a zero loss that still reaches every parameter, so the optimiser step and
            # a distributed all-reduce see the same parameters as on any other batch
            zero = sum(p.sum() for p in self.parameters()) * 0.0
            return {"total": zero, "bce": zero.detach(), "adds": zero.detach(), "width": zero.detach()}
        xyz, out, sub = predicted
        # the shared loss expects (B, T, P, ...): CGN has T = 1
        out = {k: v[:, None] for k, v in out.items()}
        sub = {k: v if k == "grasps" else v[:, None] for k, v in sub.items()}
        return grasp_losses(xyz[:, None], out, sub, self.loss_cfg)

    @torch.no_grad()
    def point_scores(self, batch: dict) -> tuple[Tensor, Tensor]:
        predicted = self._predict_with_labels(batch)
        if predicted is None:
            return torch.zeros(0), torch.zeros(0, dtype=torch.bool)
        _, out, sub = predicted
        return torch.sigmoid(out["logit"]).reshape(-1), sub["labels"].reshape(-1)
