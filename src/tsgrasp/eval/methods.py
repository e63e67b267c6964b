"""The methods under evaluation behind one call: newest-frame confidences and grasps from a window of points.

Every method is scored on the same newest-frame points. TSGrasp-N sees the last N frames of the window
(already in the newest camera frame); Contact-GraspNet sees the newest frame, resampled as it expects, and
its confidences at its prediction points are carried to every scored point by nearest neighbour.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from ..model.cgn import ContactGraspNet, nearest_index
from ..model.net import predict_newest


@dataclass
class Prediction:
    conf: torch.Tensor  # (P,) per scored newest-frame point
    positions: torch.Tensor  # (S, 3) where the method put grasps (contact points, newest camera frame)
    grasp_conf: torch.Tensor  # (S,)
    poses: torch.Tensor  # (S, 4, 4)
    seconds: float  # raw points in → decoded grasps out


class Method:
    """A named model with the window length it consumes."""

    def __init__(self, name: str, model: torch.nn.Module) -> None:
        self.name, self.model = name, model.eval()
        self.frames = model.cfg.frames

    @torch.no_grad()
    def predict(self, window: list[torch.Tensor], generator: torch.Generator | None = None) -> Prediction:
        """``window``: per-frame clouds ``(P_i, 3)`` in the newest camera frame, oldest first (newest last)."""
        t0 = time.perf_counter()
        newest = window[-1]
        if isinstance(self.model, ContactGraspNet):
            out = self.model.predict(newest, generator)
            conf = out["conf"][nearest_index(newest, out["points"])]
            pred = Prediction(conf, out["points"], out["conf"], out["poses"], 0.0)
        else:
            pred = self.predict_tsgrasp(window[-self.frames :])
        pred.seconds = time.perf_counter() - t0
        return pred

    def predict_tsgrasp(self, frames: list[torch.Tensor]) -> Prediction:
        pts, poses, conf, _ = predict_newest(self.model, frames)
        return Prediction(conf, pts, conf, poses, 0.0)
