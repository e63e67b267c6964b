"""``tsgrasp evaluate``: precision–recall, success–coverage, timing and sensor consistency on held-out scenes.

Protocol (paper IV): each test trajectory gives a window of its last N = 4 frames; TSGrasp-4 sees the window,
TSGrasp-1 and Contact-GraspNet the newest frame alone, and all are scored on the same newest-frame points and
labels (positive within 5 mm of a contact of a positive scene grasp). Counts are summed over frames (micro
average). Coverage counts all GT contacts of the scene, occluded ones included, so visible points bound it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..data.dataset import DatasetConfig, GraspDataset
from ..train.presets import TABLETOP_WORKSPACE
from .consistency import ConsistencyConfig, consistency_rmse
from .methods import Method
from .metrics import coverage_counts, coverage_upper_bound, pr_counts, thresholds

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvaluateConfig:
    """Evaluate shipped models on held-out test scenes and write a report."""

    data: Path | None = Path("data/test")
    """Data set directory (its test split is used). Ignored with --objects."""
    out: Path = Path("report")
    """Report directory: report.md, PNG figures, CSV/JSON numbers."""
    methods: tuple[str, ...] = ("tsgrasp-4", "tsgrasp-1", "contact-graspnet")
    """Shipped models to compare."""
    objects: Path | None = None
    """Evaluate on scenes generated on the fly from this directory of meshes instead of --data."""
    scenes: int = 100
    """Test scenes (trajectories) to evaluate, at most."""
    seed: int = 0
    """Seed of point sampling, generated scenes and sensor noise."""
    points_per_frame: int = 12000
    """Points per frame given to every method (the shipped CPU models' training density)."""
    workspace: tuple[float, float, float, float, float, float] | None = TABLETOP_WORKSPACE
    """World-frame crop applied before sampling (as in the CPU presets); None keeps the whole frame."""
    n_thresholds: int = 1000
    """Confidence thresholds of the curves."""
    warmup: int = 2
    """Frames per method left out of the timing statistics."""
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    split: str = "test"
    """Data split to evaluate."""

    def __post_init__(self) -> None:
        # accept the comma form too: --methods tsgrasp-4,tsgrasp-1,contact-graspnet
        names = tuple(n for m in self.methods for n in m.split(",") if n)
        object.__setattr__(self, "methods", names)
        if not names:
            raise ValueError("methods: expected at least one model name")
        if self.scenes < 1:
            raise ValueError(f"scenes must be >= 1, got {self.scenes}")
        if self.data is None and self.objects is None:
            raise ValueError("give --data or --objects")


@dataclass
class MethodStats:
    pr: np.ndarray
    cov: np.ndarray
    times: list[float] = field(default_factory=list)


def load_methods(names: tuple[str, ...], loader: Callable[[str], torch.nn.Module] | None = None) -> list[Method]:
    from ..model.pretrained import load_pretrained

    loader = loader or load_pretrained
    return [Method(n, loader(n)) for n in names]


def dataset_for(cfg: EvaluateConfig) -> GraspDataset:
    root = cfg.data
    if cfg.objects is not None:
        root = generate_from_objects(cfg)
    dcfg = DatasetConfig(frames=4, points_per_frame=cfg.points_per_frame, workspace=cfg.workspace, seed=cfg.seed)
    ds = GraspDataset(root, cfg.split if cfg.objects is None else None, dcfg)
    if len(ds) == 0:
        raise ValueError(f"{root} has no {cfg.split} examples")
    return ds


def generate_from_objects(cfg: EvaluateConfig) -> Path:
    from ..data.generate import GenerateConfig, generate
    from ..data.library import LibraryConfig

    out = cfg.out / "scenes"
    gen = GenerateConfig(out=out, scenes=cfg.scenes, trajectories_per_scene=1, seed=cfg.seed,
                         library=LibraryConfig(mesh_dir=cfg.objects), split_fractions=(0.0, 0.0, 1.0),
                         object_split=False)
    for _ in generate(gen):
        pass
    return out


def window_of(example: dict) -> list[torch.Tensor]:
    return [example["points"][t][example["point_valid"][t]] for t in range(len(example["points"]))]


def run_evaluation(cfg: EvaluateConfig, methods: list[Method]) -> Iterator[tuple[str, int, int, dict | None]]:
    """Evaluate; yields ``(stage, done, total, result)`` progress, the last item carrying the results dict."""
    ds = dataset_for(cfg)
    n = min(cfg.scenes, len(ds))
    ths = thresholds(cfg.n_thresholds)
    stats = {m.name: MethodStats(np.zeros((len(ths), 3), np.int64), np.zeros((len(ths), 2), np.int64))
             for m in methods}
    bound = np.zeros(2, np.int64)
    n_points = n_pos = 0
    for i in range(n):
        ex = ds[i]
        window = window_of(ex)
        labels = ex["labels"][-1][ex["point_valid"][-1]].numpy()
        newest = window[-1].numpy()
        contacts = ex["contacts"].numpy()
        bound += coverage_upper_bound(newest, contacts)
        n_points += len(labels)
        n_pos += int(labels.sum())
        for m in methods:
            pred = m.predict(window, torch.Generator().manual_seed(cfg.seed + i))
            conf = pred.conf.numpy()
            s = stats[m.name]
            s.pr += pr_counts(conf, labels, ths)
            s.cov += coverage_counts(newest, conf, contacts, ths)
            s.times.append(pred.seconds)
        yield "scenes", i + 1, n, None
    results = summarize(stats, ths, bound, cfg, n, n_points, n_pos)
    if cfg.consistency.enabled:
        table: dict = {}
        for done, total, table in consistency_rmse(ds, methods, min(cfg.consistency.scenes, n), cfg):  # noqa: B007
            yield "consistency", done, total, None
        results["consistency"] = table
    yield "done", n, n, results


def summarize(stats: dict[str, MethodStats], ths: np.ndarray, bound: np.ndarray, cfg: EvaluateConfig,
              n: int, n_points: int, n_pos: int) -> dict:
    from .metrics import average_precision_from_curve, precision_recall

    out = {"config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)), "frames": n,
           "scored_points": n_points, "positive_rate": n_pos / max(n_points, 1),
           "coverage_upper_bound": float(bound[0] / max(bound[1], 1)), "thresholds": ths.tolist(), "methods": {}}
    for name, s in stats.items():
        precision, recall = precision_recall(s.pr)
        coverage = s.cov[:, 0] / np.maximum(s.cov[:, 1], 1)
        t = np.array(s.times[cfg.warmup :] if len(s.times) > cfg.warmup else s.times)
        out["methods"][name] = {
            "ap": average_precision_from_curve(precision, recall),
            "precision": precision.tolist(), "recall": recall.tolist(), "coverage": coverage.tolist(),
            "time_mean_s": float(t.mean()), "time_std_s": float(t.std()), "time_n": len(t),
        }
    return out
