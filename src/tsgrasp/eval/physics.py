"""Physics columns of the evaluation: the top-k selected grasps of every method executed in MuJoCo.

For each test frame, each method's grasps are ranked by the streaming selection (``methods.RANKING``: the
API's selection without a confidence threshold) and its first k are executed, each in a fresh copy of the
scene (``sim.trial``). ``success@k`` is the share of successes among the first k per frame, averaged over
frames; a frame with fewer than k grasps counts the missing ones as failures.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..sim import DecompositionConfig, SimConfig, SimObject, TrialJob, TrialResult
from ..stream.selection import SelectionConfig
from .methods import RANKING, Prediction
from .metrics import frame_weights, interval


@dataclass(frozen=True)
class PhysicsEvalConfig:
    """Which grasps are executed in physics and how."""

    enabled: bool = True
    """Execute the top-k grasps of every method in MuJoCo (``tsgrasp.sim``)."""
    top_k: tuple[int, ...] = (1, 5, 10)
    """The k of the success@k columns."""
    opening: Literal["max", "predicted"] = "max"
    """Open the fingers fully before the approach (what a Panda does by default), or to the predicted
    width plus ``extra_opening``."""
    extra_opening: float = 0.01
    """Margin added to a predicted width, metres."""
    collision_check: bool = True
    """Rank only grasps whose open hand (at ``opening``) holds none of the newest frame's points, the
    streaming selection's ``collision_check`` (on there by default too): what a robot would do before
    executing (no method's own). ``--physics.no-collision-check`` executes the unchecked ranking."""
    fit_table: bool = True
    """Also rank only grasps whose open hand stays above the support plane fitted to the newest frame's
    points (``SelectionConfig.fit_support``, on in the detector by default too); ``--physics.no-fit-table``
    turns it off."""
    table_check: bool = False
    """Check against the trials' own table top instead (world z = 0; ``SelectionConfig.support_z``): what a
    robot that knows its table height can do."""
    workers: int = 2
    """Worker processes for the trials."""
    sim: SimConfig = field(default_factory=SimConfig)
    parts: DecompositionConfig = field(default_factory=DecompositionConfig)

    def __post_init__(self) -> None:
        if not self.top_k or min(self.top_k) < 1:
            raise ValueError(f"top_k must hold positive integers, got {self.top_k}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")


def physics_ranking(cfg: PhysicsEvalConfig) -> SelectionConfig:
    """``methods.RANKING`` (every method's own ranking) with the hand check at the opening the trials use
    (``collision_check``) and the check against the fitted table top (``fit_table``) or, with ``table_check``,
    the known one; with none of them it ranks as ``RANKING`` does."""
    return dataclasses.replace(RANKING, collision_check=cfg.collision_check, collision_opening=cfg.opening,
                               extra_opening=cfg.extra_opening, support_z=0.0 if cfg.table_check else None,
                               fit_support=cfg.fit_table)


def job_grasps(pred: Prediction, T_world_latest: np.ndarray, cfg: PhysicsEvalConfig
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """The first ``max(top_k)`` selected grasps of a prediction in the world ``(M, 4, 4)``, and their openings
    ``(M,)`` (None: open fully)."""
    idx = pred.selected[: max(cfg.top_k)]
    grasps = np.asarray(T_world_latest, np.float64) @ pred.poses[idx].double().numpy()
    openings = None
    if cfg.opening == "predicted":
        openings = np.minimum(pred.widths[idx].double().numpy() + cfg.extra_opening, cfg.sim.gripper.max_width)
    return grasps.reshape(-1, 4, 4), openings


def frame_job(objects: list[SimObject], grasps: np.ndarray, openings: np.ndarray | None, seed: int,
              index: int) -> TrialJob:
    """Test frame ``index``'s grasps as one job, its trials seeded apart from every other frame's."""
    return TrialJob(objects, grasps, openings, seed, index * 1000)


def success_at_k(frames: list[list[TrialResult]], top_k: tuple[int, ...]) -> dict:
    """``success@k`` per k (missing grasps count as failures), trial count, outcome counts, and each frame's
    successes in rank order (``per_frame``, 0/1), which pair two methods' trials frame by frame."""
    out: dict = {"per_frame": [[int(r.success) for r in res] for res in frames]}
    for k in top_k:
        out[f"success@{k}"] = float(frame_success(out, k).mean()) if frames else None
    out["frames"] = len(frames)
    out["trials"] = sum(len(r) for r in frames)
    out["outcomes"] = dict(sorted(Counter(r.outcome for res in frames for r in res).items()))
    return out


def frame_success(physics: dict, k: int) -> np.ndarray:
    """Per-frame success@k ``(F,)`` from :func:`success_at_k`'s ``per_frame`` (missing grasps fail)."""
    if "per_frame" not in physics:
        raise ValueError("physics results without 'per_frame' successes (written before they were recorded)")
    return np.array([sum(res[:k]) / k for res in physics["per_frame"]], dtype=np.float64)


def paired_success_difference(a: dict, b: dict, k: int = 1, n_boot: int = 1000,
                              seed: int = 0) -> tuple[float, float, float]:
    """success@k of ``a`` minus ``b`` (two methods' :func:`success_at_k` on the same frames) and its paired
    bootstrap 95 % interval over frames (the frame resampling of the AP intervals, ``metrics.frame_weights``):
    the two methods' trials share a scene and a frame, so resampling frames keeps what makes a scene hard for
    both out of the difference."""
    x, y = frame_success(a, k), frame_success(b, k)
    if x.shape != y.shape or not len(x):
        raise ValueError(f"expected per-frame successes of the same frames, got {len(x)} and {len(y)} frames")
    d = x - y
    lo, hi = interval(frame_weights(len(d), n_boot, seed) @ d / len(d))
    return float(d.mean()), lo, hi
