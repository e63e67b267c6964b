"""Coarse temporal fusion (``TSGraspConfig.fusion = "coarse"``): a multi-frame TSGrasp whose per-frame work is
exactly reusable across pushes.

**Why the paper's formulation reuses nothing.** Eq. 5 re-expresses every frame of the window in the newest
camera frame and the window is voxelized there; when the next frame arrives the grid moves with the camera,
so every voxel key, kernel map and activation of the older frames changes. The only exact reuse left is each
frame's back-projected points (what ``GraspDetector`` keeps).

**This formulation.** Each frame is voxelized in *its own* camera frame and run through the 3-D encoder up
to level ``L = fusion_level`` (stem, then ``L`` down-convolutions and blocks): that depends on the frame
alone, so a stream computes it once, when the frame is newest, and keeps the level-``L`` sites and features
(:class:`FrameCode`). At level ``L`` every older frame's sites are carried into the newest camera's
level-``L`` grid (site centre moved by ``T_latest_i``, features mean-pooled per cell), each newest site
gathers what every window slot holds at its cell, and a residual MLP (:class:`TemporalFusion`) mixes that
into the newest frame's level-``L`` features. Everything after (levels ``L+1 ..``, the decoder, the heads)
runs in 3-D on the newest frame alone. Per push that is one frame's U-Net plus a few milliseconds.

A 4-D residual block over the slots (3^4 submanifold kernels at level 2: 24k sites for the benchmark window)
was tried first: on one thread it cost about as much as the newest frame's whole U-Net, so the per-cell
gather replaced it; the per-frame encoder's receptive field already gives each cell its spatial context.
What the older frames contribute is what they saw at the newest frame's occupied 2 cm cells: geometry in
cells the newest frame does not see at all does not reach it (the 4-D U-Net can carry it through its coarse
levels).

The fusion MLP's last layer starts at zero, so the module is the identity and a network made by
:func:`from_single_frame` returns a trained TSGrasp-1's outputs exactly, whatever the older frames hold.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from .. import sparse as sp
from ..sparse.index import KeyLayout, unique_rows
from ..sparse.kmap import downsample
from .heads import heads_where_confident


@dataclass
class FrameCode:
    """What a frame leaves for later pushes: its level-``L`` sites in its own camera grid and their features."""

    coords: Tensor  # (n, 4) int64 [0, x, y, z] in level-L units of the frame's own camera grid
    feats: Tensor  # (n, C)


class TemporalFusion(nn.Module):
    """Residual mix of each newest level-``L`` site with the same cell of every window slot.

    Input per newest site: the slots' features at its cell ``(frames, C)`` (the newest slot holds the site's own
    features; zeros where a frame saw nothing there) and their occupancy ``(frames,)``; output
    ``feats + MLP(all of it)``. The MLP's last layer starts at zero, so the module starts as the identity.
    """

    def __init__(self, channels: int, frames: int) -> None:
        super().__init__()
        self.mix = nn.Sequential(nn.Linear(frames * (channels + 1), channels), nn.ReLU(), nn.Linear(channels, channels))
        with torch.no_grad():
            self.mix[2].weight.zero_()
            self.mix[2].bias.zero_()

    def forward(self, feats: Tensor, slots: Tensor, occupied: Tensor) -> Tensor:
        """``feats (n, C)``, ``slots (n, frames, C)``, ``occupied (n, frames)`` → ``(n, C)``."""
        z = torch.cat([slots.flatten(1), occupied.to(slots.dtype)], 1)
        return feats + self.mix(z).to(feats.dtype)


def level_channels(net, level: int) -> int:
    """Feature width of encoder level ``level`` (0: the stem)."""
    return net.cfg.unet.init_dim if level == 0 else net.cfg.unet.widths[level - 1]


def encode_to(backbone, x: sp.SparseTensor, level: int) -> list[sp.SparseTensor]:
    """Stem and encoder outputs of levels ``0 .. level``, finest first."""
    levels = [backbone.stem(x)]
    for i in range(level):
        levels.append(backbone.enc[i](backbone.down[i](levels[-1])))
    return levels


def moved_sites(code: FrameCode, T: Tensor, cell: float, max_range: float | None) -> tuple[Tensor, Tensor]:
    """An older frame's level-``L`` sites in the newest camera's grid: unique cells ``(m, 4)`` and their mean
    features. Site centres are moved by ``T = T_latest_i``; centres farther than ``max_range`` from the newest
    camera are dropped (their keys could overflow, and no grasp is that far)."""
    centres = (code.coords[:, 1:].to(T.dtype) + 0.5) * cell
    p = centres @ T[:3, :3].T + T[:3, 3]
    keep = torch.isfinite(p).all(1) if max_range is None else p.norm(dim=1) <= max_range
    cells = torch.cat([code.coords[keep, :1], torch.floor(p[keep] / cell).long()], 1)
    unique, inverse = unique_rows(cells)
    f = code.feats[keep]
    counts = torch.bincount(inverse, minlength=len(unique)).clamp_min(1)
    pooled = f.new_zeros((len(unique), f.shape[1])).index_add_(0, inverse, f) / counts[:, None].to(f.dtype)
    return unique, pooled


def lookup(cells: Tensor, queries: Tensor) -> tuple[Tensor, Tensor]:
    """For each query row, whether ``cells`` holds it and at which row (rows of a miss are arbitrary)."""
    if len(cells) == 0:
        return torch.zeros(len(queries), dtype=torch.bool, device=queries.device), queries.new_zeros(len(queries))
    layout = KeyLayout.fit(torch.cat([cells, queries]))
    keys, order = torch.sort(layout.pack(cells))
    q = layout.pack(queries)
    pos = torch.searchsorted(keys, q).clamp_max(len(keys) - 1)
    return keys[pos] == q, order[pos]


def gather_slots(codes: list[FrameCode], T_latest: Tensor, slots: list[int], frames: int, cell: float,
                 max_range: float | None = None) -> tuple[Tensor, Tensor]:
    """Per newest site (``codes[-1]``, in its order), every slot's features at its cell ``(n, frames, C)`` and
    their occupancy ``(n, frames)``. ``codes`` oldest first with their ``T_latest (F, 4, 4)`` (the newest's is
    not read: its sites already are the newest grid's) and time ``slots``."""
    newest = codes[-1]
    n, C = newest.feats.shape
    out = newest.feats.new_zeros((n, frames, C))
    occupied = torch.zeros((n, frames), dtype=torch.bool, device=newest.feats.device)
    out[:, slots[-1]] = newest.feats
    occupied[:, slots[-1]] = True
    for code, T, slot in zip(codes[:-1], T_latest[:-1], slots[:-1], strict=True):
        cells, pooled = moved_sites(code, T, cell, max_range)
        hit, row = lookup(cells, newest.coords)
        out[hit, slot] = pooled[row[hit]].to(out.dtype)
        occupied[hit, slot] = True
    return out, occupied


def fuse(net, codes: list[FrameCode], T_latest: Tensor, slots: list[int], max_range: float | None = None) -> Tensor:
    """Fused level-``L`` features ``(n_newest, C)`` of the newest frame (``codes[-1]``), in its site order."""
    cell = net.cfg.voxel_size * 2**net.cfg.fusion_level
    T_latest = T_latest.to(codes[-1].feats.device, torch.float64)  # poses come from numpy, on the CPU
    gathered, occupied = gather_slots(codes, T_latest, slots, net.cfg.frames, cell, max_range)
    return net.fusion(codes[-1].feats, gathered, occupied)


def decode_newest(net, levels: list[sp.SparseTensor]) -> sp.SparseTensor:
    """The rest of the U-Net on the newest frame: encoder levels after ``L``, then the decoder and final conv,
    from its levels ``0 .. L`` (level ``L`` already fused)."""
    bb = net.backbone
    levels = list(levels)
    for i in range(len(levels) - 1, 4):
        levels.append(bb.enc[i](bb.down[i](levels[-1])))
    out = levels.pop()
    for up, dec in zip(bb.up, bb.dec, strict=True):
        skip = levels.pop()
        out = dec(sp.cat(up(out, skip), skip))
    return bb.final(out)


def newest_levels(levels: list[sp.SparseTensor], frames: int) -> tuple[list[sp.SparseTensor], list[Tensor]]:
    """The newest frame of every window out of batched per-frame levels (batch index ``b·frames + t``): tensors
    with batch index ``b`` sharing one cache chain (so the decoder's strided maps take their fast path), and
    per level the selected rows of the batched tensor."""
    out, picked = [], []
    for x in levels:
        keep = (x.coords[:, 0] % frames == frames - 1).nonzero()[:, 0]
        if not out:
            coords = x.coords[keep].clone()
            coords[:, 0] //= frames
            y = sp.SparseTensor(coords, x.feats[keep], x.stride)
        else:
            child, _ = downsample(out[-1].cache, 2)
            y = sp.SparseTensor(child.coords, x.feats[keep], child.stride, child)
        out.append(y)
        picked.append(keep)
    return out, picked


def codes_of(level: sp.SparseTensor, frames: int, batch: int) -> tuple[list[FrameCode], Tensor]:
    """Per-frame codes of window ``batch`` from a batched level tensor (batch index ``b·frames + t``), and the
    rows of its newest frame."""
    codes = []
    for t in range(frames):
        keep = (level.coords[:, 0] == batch * frames + t).nonzero()[:, 0]
        c = level.coords[keep].clone()
        c[:, 0] = 0
        codes.append(FrameCode(c, level.feats[keep]))
    return codes, keep


def forward_window(net, points_own: Tensor, T_latest: Tensor) -> dict[str, Tensor]:
    """Outputs ``(B, 1, P, ...)`` at the newest frame's points of windows ``points_own (B, T, P, 3)`` (each frame
    in its own camera frame) with ``T_latest (B, T, 4, 4)`` (frame ``i`` → newest camera; the last is I)."""
    B, T, P, _ = points_own.shape
    if T_latest.shape != (B, T, 4, 4):
        raise ValueError(f"T_latest: expected shape {(B, T, 4, 4)}, got {tuple(T_latest.shape)}")
    idx = torch.arange(B * T * P, device=points_own.device)
    x = sp.voxelize(points_own.reshape(-1, 3), idx // P, None, net.cfg.voxel_size)
    L = net.cfg.fusion_level
    levels = encode_to(net.backbone, x, L)
    newest, picked = newest_levels(levels, T)
    # rows are parity-major, so windows interleave: place each window's fused rows where its newest sites are
    position = torch.full((len(levels[L]),), -1, dtype=torch.long, device=x.coords.device)
    position[picked[L]] = torch.arange(len(picked[L]), device=x.coords.device)
    fused = torch.empty_like(newest[L].feats)
    for b in range(B):
        codes, rows = codes_of(levels[L], T, b)
        fused[position[rows]] = fuse(net, codes, T_latest[b].to(torch.float64), list(range(T))).to(fused.dtype)
    newest[L] = newest[L].replace(fused)
    feats = decode_newest(net, newest).feats
    in_newest = torch.full((len(levels[0]),), -1, dtype=torch.long, device=x.coords.device)
    in_newest[picked[0]] = torch.arange(len(picked[0]), device=x.coords.device)
    voxel = in_newest[x.cache.point_index.reshape(B, T, P)[:, -1].reshape(-1)]
    out = net.heads(feats[voxel])
    return {k: v.reshape(B, 1, P, *v.shape[1:]) for k, v in out.items()}


def encode_frame(net, points_own: Tensor) -> tuple[list[sp.SparseTensor], FrameCode]:
    """One frame ``(P, 3)`` in its own camera frame: its levels ``0 .. L`` and the code later pushes reuse."""
    x = sp.voxelize(points_own, None, None, net.cfg.voxel_size)
    levels = encode_to(net.backbone, x, net.cfg.fusion_level)
    return levels, FrameCode(levels[-1].coords, levels[-1].feats)


def predict_cached(net, levels: list[sp.SparseTensor], codes: list[FrameCode], T_latest: Tensor,
                   slots: list[int] | None = None, max_range: float | None = None,
                   min_conf: float | None = None) -> dict[str, Tensor]:
    """Outputs at the newest frame's points from its ``levels`` (:func:`encode_frame`) and the window's codes
    (oldest first, the newest's last) with their ``T_latest (F, 4, 4)``. ``slots``: each code's time
    coordinate, by default the last ``len(codes)`` of ``0 .. frames - 1`` (a window still filling).
    ``min_conf``: geometry only where the confidence reaches it (:func:`~.heads.heads_where_confident`)."""
    if slots is None:
        slots = list(range(net.cfg.frames - len(codes), net.cfg.frames))
    fused = fuse(net, codes, T_latest, slots, max_range)
    levels = [*levels[:-1], levels[-1].replace(fused.to(levels[-1].feats.dtype))]
    # once per voxel: its points share its features
    out = heads_where_confident(net.heads, decode_newest(net, levels).feats, min_conf)
    return {k: v[levels[0].cache.point_index] for k, v in out.items()}


def to_own_frame(points: Tensor, T_latest: Tensor) -> Tensor:
    """``inv(T_latest_i) · p``: points ``(..., P, 3)`` given in the newest camera frame back in frame ``i``'s own,
    for ``T_latest (..., 4, 4)`` (batched alike), in float64 then ``points``' dtype."""
    T = T_latest.to(torch.float64)
    return ((points.double() - T[..., None, :3, 3]) @ T[..., :3, :3]).to(points.dtype)


def own_frames(frames: list[Tensor], T_latest: list[np.ndarray] | Tensor) -> list[Tensor]:
    """Clouds given in the newest camera frame back in their own camera frames (:func:`to_own_frame`); the
    newest (last) is its own frame already and is returned as it is, not round-tripped through its ≈ I pose."""
    older = zip(frames[:-1], list(T_latest)[: len(frames) - 1], strict=True)
    return [*(to_own_frame(f, torch.as_tensor(np.asarray(T, dtype=np.float64))) for f, T in older), frames[-1]]


def from_single_frame(net1, frames: int, fusion_level: int = 2):
    """A coarse-fusion ``frames``-frame network starting exactly at the trained 1-frame ``net1``."""
    from .net import TSGraspNet

    if net1.cfg.unet.D != 3 or net1.cfg.frames != 1:
        raise ValueError(f"from_single_frame expects a single-frame (D = 3) network, got frames={net1.cfg.frames}, "
                         f"D={net1.cfg.unet.D}")
    cfg = dataclasses.replace(net1.cfg, frames=frames, fusion="coarse", fusion_level=fusion_level)
    net = TSGraspNet(cfg)
    missing, unexpected = net.load_state_dict(net1.state_dict(), strict=False)
    if unexpected or any(not k.startswith("fusion.") for k in missing):
        raise ValueError(f"from_single_frame: state mismatch (missing {missing}, unexpected {unexpected})")
    net.heads.temperature = net1.heads.temperature
    return net.train(net1.training)
