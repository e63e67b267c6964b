"""The keyframe state of a keyed stream (``DetectorConfig.keyframe_every > 1``, ``tsgrasp.model.keyframe``).

A keyed push expresses the window in the frame of a keyframe camera kept for ``every`` pushes instead of the
newest camera's (Eq. 5), so each frame is voxelized and passed through the stem once, when it first enters the
keyframe's grid, and each pair of frames through the first strided level once (the slice cache). The grasps come
back rotated from the keyframe's camera into the newest's. The detector owns one :class:`KeyedStream` and
snapshots its :attr:`~KeyedStream.key` around each push, so that a push that raises leaves it as it was.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import torch

from ..geometry import compose, invert, transform_points
from ..model.keyframe import KeyedFrame, SliceCache, encode_keyed, predict_keyed, rotate_outputs
from ..model.net import TSGraspNet, decode_grasps, pad_window
from ..precision import autocast

log = logging.getLogger(__name__)


class WindowFrame(Protocol):
    """What a keyed push reads and writes on each window frame (the detector's ``_Frame``)."""

    points_cam: torch.Tensor
    T_world_cam: np.ndarray
    keyed: KeyedFrame | None
    keyed_under: int
    keyed_dropped: int


Key = tuple[int, np.ndarray, int]
"""A keyframe: its id, ``T_world_K`` and the pushes made in it so far."""


class KeyedStream:
    """Which keyframe the pushes use, and the first strided level's slices kept between them."""

    def __init__(self, model: TSGraspNet, every: int, max_range: float):
        self.model, self.every, self.max_range = model, every, max_range
        self.key: Key | None = None
        self.keys_made = 0
        self.slices: SliceCache = {}

    def reset(self) -> None:
        """Start afresh: the next push makes a new keyframe."""
        self.key = None
        self.slices.clear()

    def keyframe(self, window: Sequence[WindowFrame]) -> tuple[int, np.ndarray, torch.Tensor]:
        """The keyframe this push uses (id, ``T_world_K``) and the newest frame's points in it: kept for
        ``every`` pushes, and new when the window starts afresh or the newest points would lie beyond
        ``max_range`` of it."""
        newest = window[-1]
        if self.key is not None and self.key[2] < self.every and len(window) > 1:
            pts = transform_points(torch.from_numpy(compose(invert(self.key[1]), newest.T_world_cam)).float(),
                                   newest.points_cam)
            if bool((pts.norm(dim=1) <= self.max_range).all()):
                self.key = (self.key[0], self.key[1], self.key[2] + 1)
                return self.key[0], self.key[1], pts
        self.keys_made += 1
        self.key = (self.keys_made, newest.T_world_cam, 1)
        return self.key[0], self.key[1], newest.points_cam

    def encode_new(self, window: Sequence[WindowFrame], key: int, T_world_K: np.ndarray, newest_K: torch.Tensor,
                   dtype: torch.dtype, device: torch.device) -> None:
        """Voxelize and stem the window frames not yet in keyframe ``key``'s grid."""
        T_K_world = invert(T_world_K)
        for f in window:
            if f.keyed_under == key:
                continue
            if f is window[-1]:  # keyframe() put it in K already, all of it within range
                pts = newest_K
            else:  # outside the autocast region: a bf16 matmul would round the points to ~1 cm at 1.5 m
                pts = transform_points(torch.from_numpy(compose(T_K_world, f.T_world_cam)).float(), f.points_cam)
            near = pts.norm(dim=1) <= self.max_range
            f.keyed_dropped = int((~near).sum())
            pts = pts[near]
            with autocast(dtype, device):
                keyed = encode_keyed(self.model, pts.to(device)) if len(pts) else None
            f.keyed, f.keyed_under = keyed, key

    def run(self, window: Sequence[WindowFrame], frames: int, timings: dict[str, float], dtype: torch.dtype,
            device: torch.device, min_conf: float, pad: bool = False):
        """A keyframe push over ``window`` (oldest first, at most ``frames``): encode what is new, assemble the
        window from the frames' pieces, run the rest of the net, rotate the grasps from the keyframe's camera
        into the newest's. ``pad``: a window still filling repeats its oldest frame in the empty older slots
        (``DetectorConfig.pad_window``). Returns the newest points, poses, confidences, widths and the points left
        out (beyond ``max_range`` of the keyframe camera)."""
        t0 = time.perf_counter()
        key, T_world_K, newest_K = self.keyframe(window)
        self.encode_new(window, key, T_world_K, newest_K, dtype, device)
        t1 = time.perf_counter()
        # padded, the oldest frame fills the empty slots as in the Eq. 5 path (a slice of one frame repeated is a
        # slice like any other: the cache keys it by its members)
        slotted = pad_window(list(window), frames) if pad else window
        first = frames - len(slotted)
        kept = [(first + j, f.keyed) for j, f in enumerate(slotted) if f.keyed is not None]
        with autocast(dtype, device):
            out = predict_keyed(self.model, [k for _, k in kept], [s for s, _ in kept], min_conf, self.slices)
        out = rotate_outputs(out, compose(invert(window[-1].T_world_cam), T_world_K))
        pts = window[-1].points_cam.to(device)
        poses, conf, width = decode_grasps(pts, out)
        timings.update(encode=t1 - t0, backbone=time.perf_counter() - t1)
        return pts, poses, conf, width, sum(f.keyed_dropped for f in window)
