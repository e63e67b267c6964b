"""TSGrasp: voxelize a window of frames, run the 4-D U-Net, slice back to points, predict grasps per point."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import torch
from torch import Tensor, nn

from .. import sparse as sp
from ..geometry import grasp_from_contact
from ..precision import autocast
from .heads import GraspHeads, HeadConfig, heads_where_confident
from .unet import SparseUNet, UNetConfig


@dataclass(frozen=True)
class TSGraspConfig:
    """The whole network: voxel size, backbone, heads, and the frame count it was trained for."""

    frames: int = 4
    """Frames per input window (1 or 4 in the paper)."""
    voxel_size: float = 0.005
    """Voxel edge, metres (paper Eq. 6)."""
    unet: UNetConfig = field(default_factory=UNetConfig)
    heads: HeadConfig = field(default_factory=HeadConfig)
    fusion: Literal["4d", "coarse"] = "4d"
    """How frames are fused: 4d, the paper's 4-D U-Net over the window voxelized in the newest camera frame;
    coarse, a 3-D U-Net per frame (in its own camera frame, so a stream reuses it) whose encoder level
    fusion_level mixes in what the older frames hold at the same cells (tsgrasp.model.fusion)."""
    fusion_level: int = 2
    """Encoder level (1-3, stride 2**level) where coarse fusion mixes the frames."""

    def __post_init__(self) -> None:
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if self.heads.in_dim != self.unet.out_dim:
            raise ValueError(f"heads.in_dim ({self.heads.in_dim}) must equal unet.out_dim ({self.unet.out_dim})")
        if self.fusion not in ("4d", "coarse"):
            raise ValueError(f"fusion must be 4d or coarse, got {self.fusion!r}")
        if self.fusion == "coarse":
            if self.unet.D != 3:
                raise ValueError(f"coarse fusion runs a 3-D U-Net per frame: needs unet.D = 3, got {self.unet.D}")
            if not 1 <= self.fusion_level <= 3:
                raise ValueError(f"fusion_level must be 1, 2 or 3, got {self.fusion_level}")
        elif self.frames > 1 and self.unet.D != 4:
            raise ValueError(f"a {self.frames}-frame network needs unet.D = 4, got {self.unet.D}")

    @property
    def coarse(self) -> bool:
        """Whether this is a coarse-fusion network (per-frame 3-D encoders, see fusion)."""
        return self.fusion == "coarse"


class TSGraspNet(nn.Module):
    """``forward(points (B, T, P, 3))`` → per-point outputs of shape ``(B, T, P, ...)``.

    Points are in the newest camera frame (Eq. 5); frame ``t`` gets time coordinate ``t``, so the 4-D
    convolutions see consecutive frames one voxel apart in time. Every point gets its voxel's features.
    """

    def __init__(self, cfg: TSGraspConfig = TSGraspConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = SparseUNet(cfg.unet)
        self.heads = GraspHeads(cfg.heads)
        if cfg.coarse:
            from .fusion import TemporalFusion, level_channels

            self.fusion = TemporalFusion(level_channels(self, cfg.fusion_level), cfg.frames)

    def voxelize(self, points: Tensor, batch: Tensor, frame: Tensor | None) -> sp.SparseTensor:
        """The input sparse tensor: coordinates ``[b, x, y, z, t]`` (``t`` dropped for 3-D nets), count features."""
        return sp.voxelize(points, batch, frame if self.cfg.unet.D == 4 else None, self.cfg.voxel_size)

    def forward_points(self, points: Tensor, batch: Tensor, frame: Tensor) -> dict[str, Tensor]:
        """Outputs ``(M, ...)`` for stamped points ``(M, 3)`` with batch and frame indices ``(M,)``.

        Frames may hold different numbers of points (the streaming API's case); ``frame`` is the time
        coordinate, the newest frame of a window being ``frames - 1``.
        """
        if self.cfg.coarse:
            raise ValueError("a coarse-fusion network needs each frame's pose: use fusion.forward_window or "
                             "predict_newest(..., poses=...)")
        if self.cfg.unet.D == 3 and len(frame) and int(frame.max()) != int(frame.min()):
            raise ValueError("this network is 3-D (single frame) but got points from several frames")
        x = self.voxelize(points, batch, frame)
        feats = sp.slice(self.backbone(x), x.cache.point_index)
        return self.heads(feats)

    def forward(self, points: Tensor, keep: Tensor | None = None) -> dict[str, Tensor]:
        """``keep (B, T)`` bool: run on the kept frames alone (each at its own time index), outputs zero at the
        others; a left-out frame costs nothing (training with ``TrainConfig.frame_dropout``)."""
        if points.ndim != 4 or points.shape[-1] != 3:
            raise ValueError(f"points: expected shape (B, T, P, 3), got {tuple(points.shape)}")
        B, T, P, _ = points.shape
        if keep is not None and keep.shape != (B, T):
            raise ValueError(f"keep: expected shape {(B, T)} (batch, frames), got {tuple(keep.shape)}")
        idx = torch.arange(B * T * P, device=points.device)
        if keep is not None:
            idx = idx[keep.repeat_interleave(P, dim=1).reshape(-1)]
        out = self.forward_points(points.reshape(-1, 3)[idx], idx // (T * P), (idx // P) % T)
        if keep is not None:
            out = {k: v.new_zeros((B * T * P, *v.shape[1:])).index_copy(0, idx, v) for k, v in out.items()}
        return {k: v.reshape(B, T, P, *v.shape[1:]) for k, v in out.items()}


def stamp_window(frames: list[Tensor], window: int) -> tuple[Tensor, Tensor]:
    """Concatenate per-frame clouds ``(P_i, 3)`` (oldest first) with time indices; the newest gets ``window - 1``,
    so a window that is still filling uses ``window - k … window - 1`` like the end of a full one."""
    first = window - len(frames)
    t = torch.cat([torch.full((len(f),), first + k, dtype=torch.long, device=f.device) for k, f in enumerate(frames)])
    return torch.cat(frames), t


def pad_window(frames: list, window: int) -> list:
    """``frames`` (oldest first, at most ``window`` of them) with the oldest repeated into the empty older slots:
    a window that is still filling then looks like one from a camera that stood still before its first frame,
    which a net trained on full windows scores better than the short window (``reports/frame-dropout``)."""
    if not frames or len(frames) > window:
        raise ValueError(f"pad_window: expected 1 to {window} frames, got {len(frames)}")
    return [frames[0]] * (window - len(frames)) + list(frames)


@torch.no_grad()
def predict_newest(model: TSGraspNet, frames: list[Tensor], timings: dict[str, float] | None = None,
                   restrict: bool = True, dtype: torch.dtype = torch.float32,
                   poses: list | None = None, min_conf: float | None = None) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Grasps at the newest frame's points of a window (clouds in the newest camera frame, oldest first).

    Returns ``points (P, 3)``, ``poses (P, 4, 4)``, ``conf (P,)``, ``width (P,)``; fills ``timings`` (seconds)
    with the voxelize / backbone / heads stages when given. The backbone runs
    :meth:`~tsgrasp.model.unet.SparseUNet.forward_rows` on the newest frame's voxels: the same outputs as the
    full forward without computing older frames' outputs in the last decoder stage (``restrict=False``: the
    full forward, for comparison). ``dtype`` bf16 runs the backbone and heads in a bf16 autocast region
    (:mod:`tsgrasp.precision`); voxelization and grasp geometry stay fp32. ``poses``: each frame's
    ``T_latest_i (4, 4)``, needed by coarse-fusion networks (ignored by the others). ``min_conf``: poses and
    widths only where the confidence reaches it, NaN elsewhere (:func:`~tsgrasp.model.heads.heads_where_confident`:
    for a caller that keeps only those grasps, as a stream does).
    """
    import time

    clock = {} if timings is None else timings
    if model.cfg.coarse:
        return predict_coarse(model, frames[-model.cfg.frames :], poses, clock, dtype, min_conf)
    t0 = time.perf_counter()
    points, t = stamp_window(frames[-model.cfg.frames :], model.cfg.frames)
    x = model.voxelize(points, torch.zeros_like(t), t)
    t1 = time.perf_counter()
    newest = t == model.cfg.frames - 1
    voxel_of_point = x.cache.point_index[newest]
    with autocast(dtype, points.device):
        # the heads run once per voxel of the newest frame, not once per point: a voxel's points share its
        # features, and the heads are per row (45 000 points are ~38 000 voxels on the benchmark window)
        if model.cfg.unet.D == 3:  # no time coordinate: every voxel is the one frame's, in point_index's order
            feats, of_point = model.backbone(x).feats, voxel_of_point
        else:
            rows = (x.coords[:, -1] == model.cfg.frames - 1).nonzero()[:, 0]
            if restrict:  # decoder only where the newest frame's outputs depend on it
                feats = model.backbone.forward_rows(x, rows)
            else:
                feats = model.backbone(x).feats[rows]
            of_point = torch.searchsorted(rows, voxel_of_point)
        t2 = time.perf_counter()
        per_voxel = heads_where_confident(model.heads, feats, min_conf)
        out = {k: v[of_point] for k, v in per_voxel.items()}
    pts = points[newest]
    poses, conf, width = decode_grasps(pts, out)
    t3 = time.perf_counter()
    clock.update(voxelize=t1 - t0, backbone=t2 - t1, heads=t3 - t2)
    return pts, poses, conf, width


def decode_grasps(points: Tensor, out: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
    """Grasp poses ``(..., 4, 4)`` (t = p + (w/2)·b − d·a), confidences ``(...)`` and widths from outputs; NaN
    widths (geometry not computed, :func:`~tsgrasp.model.heads.heads_where_confident`) give NaN poses."""
    width = out["width"]
    known = ~torch.isnan(width)
    if bool(known.all()):
        T = grasp_from_contact(points, out["baseline"], out["approach"], width)
    else:
        T = points.new_full((*points.shape[:-1], 4, 4), float("nan"))
        T[known] = grasp_from_contact(points[known], out["baseline"][known], out["approach"][known], width[known])
    return T, torch.sigmoid(out["logit"]), width


def predict_coarse(model: TSGraspNet, frames: list[Tensor], poses: list | None, clock: dict[str, float],
                   dtype: torch.dtype, min_conf: float | None = None) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """:func:`predict_newest` of a coarse-fusion network: every frame encoded on its own (what a stream caches)."""
    import time

    from .fusion import encode_frame, own_frames, predict_cached

    if poses is None or len(poses) < len(frames):
        raise ValueError(f"a coarse-fusion network needs T_latest_i for each of the {len(frames)} frames, got "
                         f"{None if poses is None else len(poses)}")
    poses = list(poses)[-len(frames):]
    t0 = time.perf_counter()
    codes = []
    with autocast(dtype, frames[-1].device):
        for f in own_frames(frames, poses):
            levels, code = encode_frame(model, f)
            codes.append(code)
        t1 = time.perf_counter()
        T = torch.stack([torch.as_tensor(p, dtype=torch.float64) for p in poses])
        out = predict_cached(model, levels, codes, T, min_conf=min_conf)
    pts = frames[-1]
    poses_out, conf, width = decode_grasps(pts, out)
    clock.update(encode=t1 - t0, fuse_decode=time.perf_counter() - t1)
    return pts, poses_out, conf, width
