"""Keyframe streaming for a 4-D TSGrasp net without time taps: each frame's finest level made once.

The paper's formulation (Eq. 5) re-expresses the whole window in the newest camera frame at every push, so
every frame is re-voxelized and re-convolved although only one is new. If instead the window is expressed in
the frame of a *keyframe* camera ``K`` that stays fixed for a few pushes, a frame's voxels do not change
while ``K`` is kept, and in a net without time taps (``UNetConfig.time_taps=False``) neither does anything
its stem computes: the stem's kernels read only their own frame. So a stream can voxelize a frame and run
the stem on it once, when it is the newest (:func:`encode_keyed`), and each push assembles the window's
finest level from those pieces (:func:`predict_keyed`); the rest of the U-Net runs as before, its finest
decoder stage on the newest frame's own kernel map. The result equals the full forward of the window
expressed in ``K`` (``tests/model/test_keyframe.py``). What changes against Eq. 5 is only the frame the
window is expressed in: grasps are predicted in ``K`` and rotated back into the newest camera. On validation
scenes the shipped ``tsgrasp-4`` scores the same AP with ``K`` up to three frames old as with the newest
(``scripts/keyframe_accuracy.py``); the stream re-keys every ``DetectorConfig.keyframe_every`` pushes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from .. import sparse as sp
from ..sparse import kmap
from .heads import heads_where_confident
from .net import TSGraspNet


@dataclass
class KeyedFrame:
    """One frame voxelized in the keyframe's grid and passed through the stem (time coordinate 0)."""

    stem: sp.SparseTensor
    """Stem output ``(N, init_dim)`` on the frame's own sites; its cache holds the frame's kernel maps."""
    point_index: Tensor
    """``(P,)`` the stem row of each of the frame's points."""


def check_keyed(net: TSGraspNet) -> None:
    """Raise unless ``net`` is a 4-D TSGrasp net without time taps (whose stem reads only its own frame)."""
    cfg = getattr(net, "cfg", None)
    unet = getattr(cfg, "unet", None)
    if unet is None or unet.D != 4 or unet.time_taps or getattr(cfg, "coarse", False):
        got = "not a TSGrasp net" if unet is None else \
            f"D={unet.D}, time_taps={unet.time_taps}, fusion={getattr(cfg, 'fusion', '4d')}"
        raise ValueError(f"keyframe streaming needs a 4-D TSGrasp net without time taps (e.g. the shipped "
                         f"tsgrasp-4), got {got}")


def encode_keyed(net: TSGraspNet, points_K: Tensor) -> KeyedFrame:
    """Voxelize one frame's points ``(P, 3)`` (keyframe camera coordinates) and run the stem on it."""
    zeros = torch.zeros(len(points_K), dtype=torch.long, device=points_K.device)
    x = net.voxelize(points_K, zeros, zeros)
    return KeyedFrame(net.backbone.stem(x), x.cache.point_index)


def assemble(frames: list[KeyedFrame], slots: list[int]) -> sp.SparseTensor:
    """The window's stem output: each frame's rows with time coordinate ``slots[i]``, in window order."""
    coords = []
    for f, t in zip(frames, slots, strict=True):
        c = f.stem.coords.clone()
        c[:, -1] = t
        coords.append(c)
    return sp.SparseTensor(torch.cat(coords), torch.cat([f.stem.feats for f in frames]))


def predict_keyed(net: TSGraspNet, frames: list[KeyedFrame], slots: list[int],
                  min_conf: float | None = None) -> dict[str, Tensor]:
    """Head outputs at each of the newest frame's (``frames[-1]``) points, in the keyframe's coordinates.

    ``slots``: each frame's time index (the newest ``net.cfg.frames - 1``); frames without points left out.
    """
    x0 = assemble(frames, slots)
    newest = frames[-1]
    n = len(newest.stem)
    offset = len(x0) - n
    own = kmap.submanifold_map(newest.stem.cache, net.cfg.unet.block_kernel, time_taps=False)
    if offset == 0:  # a one-frame window: its map is the level's (the time coordinate is all that differs)
        kmap.share_submanifold_map(x0.cache, net.cfg.unet.block_kernel, False, own)
    rows = torch.arange(offset, offset + n, device=x0.device)
    feats = net.backbone.decode_rows(net.backbone.encode_from(x0), rows, finest=(own, offset))
    per_voxel = heads_where_confident(net.heads, feats, min_conf)
    return {k: v[newest.point_index] for k, v in per_voxel.items()}


def rotate_outputs(out: dict[str, Tensor], R_latest_K: np.ndarray) -> dict[str, Tensor]:
    """Head outputs with their directions (``baseline``, ``approach``) rotated from the keyframe's camera
    coordinates into the newest camera's; widths and confidences do not depend on the frame."""
    R = torch.as_tensor(np.asarray(R_latest_K)[:3, :3], dtype=torch.float32)
    rotated = dict(out)
    for k in ("baseline", "approach"):
        if k in out:
            rotated[k] = out[k] @ R.to(out[k]).T
    return rotated
