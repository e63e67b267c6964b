"""What ``DetectorConfig(precision="auto")`` measures: pushes of a synthetic window through the detector's own model
and settings, in fp32 and in bf16 (``tsgrasp.precision.Workload``), so the choice is the faster push rather than
the faster generic convolution."""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..precision import Workload

if TYPE_CHECKING:
    from .detector import DetectorConfig

log = logging.getLogger("tsgrasp.stream.detector")  # the warnings the synthetic pushes must not raise


PROBE_POINTS = 20_000
"""Points per frame of the synthetic window ``precision="auto"`` times pushes on (``precision_workload``)."""


def probe_frames(n: int, points: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` frames of a wavy 0.8 m surface 1.8 m ahead (within every shipped model's training ranges, so no
    range warning), the camera sliding 1 cm a frame: ``(points_cam (P, 3), T_world_cam)``."""
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        xy = rng.uniform(-0.4, 0.4, (points, 2))
        z = 1.8 + 0.05 * np.sin(8 * xy[:, :1]) + 0.03 * np.cos(6 * xy[:, 1:])
        T_world_cam = np.eye(4)
        T_world_cam[0, 3] = 0.01 * i
        frames.append((np.hstack([xy, z]).astype(np.float32), T_world_cam))
    return frames


def precision_workload(model: torch.nn.Module, cfg: DetectorConfig) -> Workload:
    """What ``precision="auto"`` times for this detector: a push of a synthetic window through the same model
    and settings (a generic convolution misjudges whole models: on a 2-core AMD EPYC with AVX512-BF16 a bf16
    probe convolution ran faster than fp32 while TSGrasp pushes ran slower)."""
    def make(dtype: torch.dtype):
        from .detector import GraspDetector  # the module that asks for this workload

        frames = probe_frames(model.cfg.frames, min(cfg.max_points_per_frame, PROBE_POINTS))  # only when timed
        name = "bf16" if dtype == torch.bfloat16 else "fp32"
        det = GraspDetector(model, dataclasses.replace(cfg, precision=name, workspace=None))
        stamp = iter(range(1, 10**9))
        with quiet(log):
            for points, T in frames[:-1]:  # fill the window, untimed
                det.push_points(points, T, next(stamp))

        def push() -> None:
            with quiet(log):
                det.push_points(*frames[-1], next(stamp))

        return push

    # the model's shape and the settings that change a push's work; weights do not
    settings = f"{model.cfg!r}:{cfg.max_points_per_frame}:{cfg.keyframe_every}:{cfg.selection!r}"
    name = getattr(model, "pretrained_name", None) or type(model).__name__
    # best of 3: with 2, CGN's probe (bf16 ~1.1x slower in whole streams) picked bf16 in one of two benchmark runs
    return Workload(f"{type(model).__name__}:{name}:{hashlib.sha1(settings.encode()).hexdigest()[:10]}", make, reps=3)


@contextmanager
def quiet(logger: logging.Logger) -> Iterator[None]:
    """The synthetic pushes of the precision probe warn nothing a user's frames caused."""
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)
