"""The methods under evaluation behind one call: grasps at the method's own prediction points, then selection.

TSGrasp-N sees the last N frames of the window (already in the newest camera frame) and predicts at every
newest-frame point (``NAME@still``: the newest frame repeated N times instead, as a still camera without the
noise's variation from frame to frame would give it, which measures what the older frames add; ``NAME@newestK``:
only the newest K < N frames, in the last K slots, as a stream that has just started gives them; ``NAME@padK``:
the same K frames with the oldest of them repeated into the empty older slots, as the detector fills a window,
``stream.detector.pad_window``);
Contact-GraspNet sees the newest frame, resampled as it expects, and predicts at its own (fewer) points. Each
method is timed from raw points to *selected* grasps — the streaming API's selection (``stream.selection``), the
same for every method — with nothing dropped inside the timer (CGN's own FPS selection is not run) and nothing
auxiliary: carrying CGN's confidences to every scored point by nearest neighbour (``Prediction.spread_to``) is a
second, separately timed column.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..model.cgn import ContactGraspNet, nearest_index
from ..model.net import pad_window, predict_newest
from ..stream.selection import SelectionConfig, select_grasps
from ..threads import ThreadPolicy

#: Ranking for the physics columns: the streaming selection without a confidence threshold, so every
#: method is judged on its best grasps whatever its calibration, and without the hand and table checks,
#: which ``physics.physics_ranking`` adds at the trials' opening.
RANKING = SelectionConfig(threshold=0.0, collision_check=False, fit_support=False)

#: A method name ending so runs the model on its window's newest frame repeated (``Method.still``).
STILL_SUFFIX = "@still"
#: A method name ending in one of these and a count K runs the model on the newest K frames of its window, alone
#: (``Method.newest``) or padded with the oldest of them (``Method.pad``).
NEWEST_SUFFIX, PAD_SUFFIX = "@newest", "@pad"


def parse_method_name(name: str) -> tuple[str, bool, int | None, bool]:
    """``(model name, still, newest K, padded)`` of ``NAME``, ``NAME@still``, ``NAME@newestK`` or ``NAME@padK``."""
    if name.endswith(STILL_SUFFIX):
        return name.removesuffix(STILL_SUFFIX), True, None, False
    for suffix in (NEWEST_SUFFIX, PAD_SUFFIX):
        base, sep, count = name.rpartition(suffix)
        if not sep:
            continue
        if not count.isdigit() or int(count) < 1:
            raise ValueError(f"methods: {name}: expected {suffix}K with a frame count K >= 1, got {suffix}{count}")
        return base, False, int(count), suffix == PAD_SUFFIX
    return name, False, None, False


def check_window_suffix(name: str, frames: int) -> None:
    """Refuse a suffix that a model seeing ``frames`` frames cannot honour."""
    _, still, newest, pad = parse_method_name(name)
    if still and frames == 1:
        raise ValueError(f"methods: {name}: {STILL_SUFFIX} repeats the newest frame across a multi-frame window, "
                         f"but {name.removesuffix(STILL_SUFFIX)} sees one frame")
    if newest is not None and newest >= frames:
        suffix = PAD_SUFFIX if pad else NEWEST_SUFFIX
        raise ValueError(f"methods: {name}: {suffix}{newest} keeps fewer frames than the model's window, "
                         f"which holds {frames}: expected K from 1 to {frames - 1}")


@dataclass
class Prediction:
    """A method's grasps for the newest frame, at its ``S`` prediction points (newest camera frame)."""

    positions: torch.Tensor  # (S, 3) contact points the grasps were predicted at
    grasp_conf: torch.Tensor  # (S,)
    poses: torch.Tensor  # (S, 4, 4) T_cam_grasp
    widths: torch.Tensor  # (S,)
    selected: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    """Indices into the S grasps chosen by the selection, most confident first."""
    seconds: float = 0.0
    """Raw points in → selected grasps out."""

    def spread_to(self, points: torch.Tensor) -> tuple[torch.Tensor, float]:
        """Confidence at each of ``points (P, 3)`` from its nearest prediction point, and the seconds it took."""
        t0 = time.perf_counter()
        conf = self.grasp_conf[nearest_index(points, self.positions)]
        return conf, time.perf_counter() - t0


class Method:
    """A named model with the window length it consumes."""

    def __init__(self, name: str, model: torch.nn.Module, selection: SelectionConfig = RANKING,
                 dtype: torch.dtype = torch.float32, threads: int | str = "auto", still: bool = False,
                 newest: int | None = None, pad: bool = False) -> None:
        self.name, self.model, self.selection = name, model.eval(), selection
        self.frames = model.cfg.frames
        self.still = still
        """The newest frame stands for every frame of the window (``STILL_SUFFIX``)."""
        self.newest = newest
        """Only the newest this many frames of the window (``NEWEST_SUFFIX``); None: all of them."""
        self.pad = pad
        """With ``newest``: the oldest kept frame repeated into the empty older slots (``PAD_SUFFIX``)."""
        self.dtype = dtype
        """bf16: the network runs in a bf16 autocast region (``tsgrasp.precision``)."""
        self.threads = ThreadPolicy(threads)
        """Torch threads per prediction (``tsgrasp.threads``): auto takes the cores other processes leave free."""
        self.threads_used: set[int] = set()

    @property
    def dense(self) -> bool:
        """Whether the method predicts at every newest-frame point (TSGrasp) or at a subsample (CGN)."""
        return not isinstance(self.model, ContactGraspNet)

    @torch.no_grad()
    def predict(self, window: list[torch.Tensor], generator: torch.Generator | None = None,
                poses: list | None = None, selection: SelectionConfig | None = None,
                T_world_cam: np.ndarray | None = None) -> Prediction:
        """``window``: per-frame clouds ``(P_i, 3)`` in the newest camera frame, oldest first (newest last);
        ``poses``: their ``T_latest_i (4, 4)``, which coarse-fusion models need; ``selection`` overrides the
        method's own; ``T_world_cam``: the newest camera's pose, which a selection with ``support_z`` needs."""
        with self.threads.applied() as k:
            self.threads_used.add(k)
            return self._predict(window, generator, poses, selection, T_world_cam)

    def _predict(self, window: list[torch.Tensor], generator: torch.Generator | None, poses: list | None,
                 selection: SelectionConfig | None, T_world_cam: np.ndarray | None) -> Prediction:
        t0 = time.perf_counter()
        if self.still:
            window = [window[-1]] * self.frames
            poses = None if poses is None else [np.eye(4)] * self.frames
        elif self.newest is not None:
            window, poses = window[-self.newest :], None if poses is None else list(poses)[-self.newest :]
            if self.pad:
                window = pad_window(window, self.frames)
                poses = None if poses is None else pad_window(poses, self.frames)
        if self.dense:
            pts, poses, conf, width = predict_newest(self.model, window[-self.frames :], dtype=self.dtype,
                                                     poses=poses)
        else:
            out = self.model.predict(window[-1], generator, select=False, dtype=self.dtype)
            pts, poses, conf, width = out["points"], out["poses"], out["conf"], out["width"]
        pred = Prediction(pts, conf, poses, width)
        pred.selected = select_grasps(pts, conf, poses, width, window[-1], selection or self.selection,
                                      T_world_cam=T_world_cam)
        pred.seconds = time.perf_counter() - t0
        return pred
