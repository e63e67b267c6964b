"""``tsgrasp evaluate``: precision–recall, success–coverage, timing and sensor consistency on held-out scenes.

Protocol (paper IV): each test trajectory gives a window of its last N = 4 frames; TSGrasp-4 sees the window,
TSGrasp-1 and Contact-GraspNet the newest frame alone, and all are scored on the same newest-frame points and
labels (positive within 5 mm of a contact of a positive scene grasp). Counts are summed over frames (micro
average). Coverage counts all GT contacts of the scene, occluded ones included, so visible points bound it.

Fair scoring: every method is scored at its own prediction points (Contact-GraspNet at its ~2 k resampled
points, labelled by the same 5 mm rule, so its coverage is bounded by where it predicts, as in the paper);
CGN's confidences spread to every point by nearest neighbour are a second, separately named entry. Times
cover raw points to selected grasps (``methods.py``). The physics columns execute each method's top-k
selected grasps in MuJoCo (``physics.py``). The results record the seed and a hash of the test data; without
``--data`` the test set is generated from the seed, so the report can be regenerated exactly.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..data.dataset import DatasetConfig, GraspDataset, poses_of
from ..data.library import LibraryConfig
from ..data.sensors import SensorName
from ..data.shards import read_scene_objects
from ..precision import Precision, check_precision, resolve_precision
from ..sim import SceneObjects
from ..threads import ThreadPolicy
from ..train.presets import TABLETOP_WORKSPACE
from .clutter import ClutterConfig
from .consistency import ConsistencyConfig, consistency_rmse
from .methods import STILL_SUFFIX, Method, Prediction
from .metrics import (
    calibration_counts,
    coverage_counts,
    coverage_upper_bound,
    expected_calibration_error,
    labels_at,
    pr_counts,
    thresholds,
)
from .physics import PhysicsEvalConfig, frame_job, physics_ranking, success_at_k
from .provenance import command_for, data_format, generate_command, hash_dataset

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvaluateConfig:
    """Evaluate shipped models on held-out test scenes and write a report."""

    data: Path | None = None
    """Data set directory (its test split is used). Without it (and without --objects) a test set of
    --scenes scenes is generated from --seed into OUT/test-data, so the report can be regenerated exactly."""
    out: Path = Path("report")
    """Report directory: report.md, PNG figures, CSV/JSON numbers."""
    methods: tuple[str, ...] = ("tsgrasp-4", "tsgrasp-1", "contact-graspnet")
    """Shipped models to compare; ``NAME@still`` runs a multi-frame model on its window's newest frame repeated, which
    measures what the older frames add (``methods.Method.still``)."""
    weights_dir: Path | None = None
    """Load the methods from this directory of model records (``<name>.json`` + ``.safetensors``, as
    ``export_pretrained`` writes them) instead of the shipped weights."""
    sensor: SensorName = "none"
    """Sensor model applied to the stored depth of every test frame before the methods see it
    (``data.sensors``, seeded by --seed): ``underwater-stereo`` tests robustness to a noisy sensor,
    ``wrist-fingers`` to the gripper hiding part of every frame."""
    objects: Path | None = None
    """Evaluate on scenes generated on the fly from this directory of meshes instead of --data."""
    library: LibraryConfig = field(default_factory=LibraryConfig)
    """How --objects meshes are imported, as in `tsgrasp generate` (--library.mesh-unit, --library.rescale,
    grasp sampling); its mesh_dir is --objects."""
    scenes: int = 100
    """Test scenes (trajectories) to evaluate, at most."""
    test_library_objects: int = 1500
    """Library size of a test set generated without --data: ~10 % of it are test objects (only those are
    built), so 1 500 gives ~150 unseen shapes (100 gave 6-10, too few to tell methods apart)."""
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
    physics: PhysicsEvalConfig = field(default_factory=PhysicsEvalConfig)
    split: str = "test"
    """Data split to evaluate."""
    protocol: Literal["scenes", "clutter"] = "scenes"
    """scenes: curves, timing, consistency and physics columns on stored test scenes; clutter: VGN's
    clutter-removal protocol in physics (``eval/clutter.py``)."""
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    precision: Precision = "fp32"
    """fp32, bf16 or auto (tsgrasp.precision) for every method's network; the report's timings and scores
    are for this precision."""
    threads: int | Literal["auto"] = "auto"
    """Torch threads per prediction of every protocol (``Method.threads``): a count, or auto: the cores other
    processes leave free (tsgrasp.threads), at most torch's own setting. Beside two 1-thread trainings on 2 cores,
    2 fixed threads ran ~10x slower."""

    def __post_init__(self) -> None:
        check_precision(self.precision, "EvaluateConfig.precision")
        ThreadPolicy(self.threads)  # validates the value
        # accept the comma form too: --methods tsgrasp-4,tsgrasp-1,contact-graspnet
        names = tuple(n for m in self.methods for n in m.split(",") if n)
        object.__setattr__(self, "methods", names)
        if not names:
            raise ValueError("methods: expected at least one model name")
        if self.scenes < 1:
            raise ValueError(f"scenes must be >= 1, got {self.scenes}")
        if self.test_library_objects < 1:
            raise ValueError(f"test_library_objects must be >= 1, got {self.test_library_objects}")
        if self.protocol == "clutter" and self.sensor != "none":
            raise ValueError(f"sensor applies to the scenes protocol (stored test frames); the clutter protocol "
                             f"renders its own frames, got sensor={self.sensor!r} with protocol='clutter'")


@dataclass
class MethodStats:
    pr: np.ndarray
    cov: np.ndarray
    times: list[float] = field(default_factory=list)
    calib: np.ndarray = field(default_factory=lambda: np.zeros((10, 3)))
    physics: list = field(default_factory=list)
    widths: list = field(default_factory=list)
    """Per frame ``(2, n)``: predicted and ground-truth width of the selected grasps at positive points."""
    frame_pr: list = field(default_factory=list)
    """Per frame its own ``pr_counts`` (the bootstrap intervals resample them)."""

    def add(self, conf: np.ndarray, labels: np.ndarray, points: np.ndarray, contacts: np.ndarray,
            ths: np.ndarray, seconds: float) -> None:
        counts = pr_counts(conf, labels, ths)
        self.pr += counts
        self.frame_pr.append(counts)
        self.cov += coverage_counts(points, conf, contacts, ths)
        self.calib += calibration_counts(conf, labels, len(self.calib))
        self.times.append(seconds)


def selected_widths(pred: Prediction, labels: np.ndarray, gt_width: np.ndarray, tree: cKDTree | None) -> np.ndarray:
    """``(2, n)`` predicted and ground-truth widths of a prediction's selected grasps whose point is a positive
    newest-frame point (a sparse method's points are matched to their nearest newest-frame point by ``tree``)."""
    sel = pred.selected.numpy()
    idx = sel if tree is None else tree.query(pred.positions[sel].numpy())[1]
    keep = labels[idx].astype(bool)
    return np.stack([pred.widths[sel].double().numpy()[keep], gt_width[idx][keep].astype(np.float64)])


def width_summary(pairs: list[np.ndarray]) -> dict:
    """Width error of selected positive grasps and the share opened narrower than the object at its contacts."""
    w = np.concatenate(pairs, axis=1) if pairs else np.zeros((2, 0))
    if w.shape[1] == 0:
        return {"n": 0}
    err = np.abs(w[0] - w[1])
    return {"n": int(w.shape[1]), "median_abs_error_mm": float(np.median(err) * 1000),
            "mean_abs_error_mm": float(err.mean() * 1000), "narrower_share": float((w[0] < w[1]).mean()),
            "median_pred_mm": float(np.median(w[0]) * 1000), "median_gt_mm": float(np.median(w[1]) * 1000)}


def spread_name(name: str) -> str:
    """The entry of a sparse method's confidences spread to every point by nearest neighbour."""
    return f"{name} (nn-spread)"


def load_methods(names: tuple[str, ...], loader: Callable[[str], torch.nn.Module] | None = None,
                 precision: Precision = "fp32", threads: int | str = "auto") -> list[Method]:
    from ..model.pretrained import load_pretrained

    loader = loader or load_pretrained
    models = [(n, loader(n.removesuffix(STILL_SUFFIX))) for n in names]
    for n, m in models:
        if n.endswith(STILL_SUFFIX) and m.cfg.frames == 1:
            raise ValueError(f"methods: {n}: {STILL_SUFFIX} repeats the newest frame across a multi-frame "
                             f"window, but {n.removesuffix(STILL_SUFFIX)} sees one frame")
    return [Method(n, m, dtype=resolve_precision(precision, next(m.parameters()).device), threads=threads,
                   still=n.endswith(STILL_SUFFIX)) for n, m in models]


def dataset_for(cfg: EvaluateConfig) -> GraspDataset:
    root = cfg.data
    if cfg.objects is not None:
        root = generate_from_objects(cfg)
    elif root is None:
        root = generate_test_set(cfg)
    dcfg = DatasetConfig(frames=4, points_per_frame=cfg.points_per_frame, workspace=cfg.workspace, seed=cfg.seed,
                         sensor=cfg.sensor)
    ds = GraspDataset(root, cfg.split if cfg.objects is None else None, dcfg)
    if len(ds) == 0:
        raise ValueError(f"{root} has no {cfg.split} examples")
    return ds


def objects_generate_config(cfg: EvaluateConfig):
    """The ``GenerateConfig`` of the scenes ``--objects`` evaluates on (the CLI runs it first with a progress
    bar; :func:`generate_from_objects` then finds it complete)."""
    from ..data.generate import GenerateConfig

    return GenerateConfig(out=cfg.out / "scenes", scenes=cfg.scenes, trajectories_per_scene=1, seed=cfg.seed,
                          library=dataclasses.replace(cfg.library, mesh_dir=cfg.objects),
                          split_fractions=(0.0, 0.0, 1.0), object_split=False, workers=cfg.physics.workers)


def generate_from_objects(cfg: EvaluateConfig) -> Path:
    from ..data.generate import generate

    gen = objects_generate_config(cfg)
    for _ in generate(gen):
        pass
    return gen.out


def generate_test_set(cfg: EvaluateConfig) -> Path:
    """A test-only data set of ``cfg.scenes`` scenes from ``cfg.seed`` (what ``--data`` omitted means)."""
    from ..data.generate import GenerateConfig, generate

    out = cfg.out / "test-data"
    gen = GenerateConfig(out=out, scenes=cfg.scenes, trajectories_per_scene=1, seed=cfg.seed,
                         split_fractions=(0.0, 0.0, 1.0), workers=cfg.physics.workers,
                         library=dataclasses.replace(LibraryConfig(), n_objects=cfg.test_library_objects))
    log.info("no --data: generating %d test scenes from seed %d into %s", cfg.scenes, cfg.seed, out)
    for _ in generate(gen):
        pass
    return out


def evaluate_command(cfg: EvaluateConfig) -> str:
    """The ``tsgrasp evaluate`` command that reruns ``cfg`` (recorded in the results)."""
    return " ".join(["tsgrasp", "evaluate", *command_for(cfg, EvaluateConfig(data=cfg.data))])


def scene_of(ds: GraspDataset, i: int) -> dict:
    """Object ids and world poses of example ``i``'s scene, and its newest camera pose (float64); reads no
    depth (the example itself was read already)."""
    path, scene_key, traj_key, start = ds.index[i]
    g = ds._file(path)[scene_key]
    newest = g[traj_key]["T_world_cams"][start + ds.cfg.frames - 1]
    return {**read_scene_objects(g), "T_world_latest": np.asarray(newest, dtype=np.float64)}


def window_of(example: dict) -> list[torch.Tensor]:
    return [example["points"][t][example["point_valid"][t]] for t in range(len(example["points"]))]


def run_evaluation(cfg: EvaluateConfig, methods: list[Method]) -> Iterator[tuple[str, int, int, dict | None]]:
    """Evaluate; yields ``(stage, done, total, result)`` progress, the last item carrying the results dict."""
    from ..sim import iter_jobs

    if cfg.protocol == "clutter":
        yield from run_clutter_protocol(cfg, methods)
        return
    ds = dataset_for(cfg)
    n = min(cfg.scenes, len(ds))
    ths = thresholds(cfg.n_thresholds)
    names = [m.name for m in methods] + [spread_name(m.name) for m in methods if not m.dense]
    stats = {k: MethodStats(np.zeros((len(ths), 4), np.int64), np.zeros((len(ths), 2), np.int64)) for k in names}
    scene_objects = SceneObjects(ds.root, cfg.physics.parts) if cfg.physics.enabled else None
    jobs, owners = [], []
    bound = np.zeros(2, np.int64)
    n_points = n_pos = 0
    test_objects: set[str] = set()
    ranking = physics_ranking(cfg.physics)
    for i in range(n):
        ex = ds[i]
        window = window_of(ex)
        labels = ex["labels"][-1][ex["point_valid"][-1]].numpy()
        newest = window[-1].numpy()
        gt_width = ex["width"][-1][ex["point_valid"][-1]].numpy()
        tree = cKDTree(newest) if not all(m.dense for m in methods) else None  # sparse methods' point matching
        contacts = ex["contacts"].numpy()
        bound += coverage_upper_bound(newest, contacts)
        n_points += len(labels)
        n_pos += int(labels.sum())
        scene = scene_of(ds, i)
        T_world_latest = scene["T_world_latest"]
        test_objects.update(str(o) for o in scene["object_ids"])
        if scene_objects is None:
            scene = None
        poses = poses_of(ex)
        for m in methods:
            pred = m.predict(window, torch.Generator().manual_seed(cfg.seed + i), poses, ranking, T_world_latest)
            conf, pts = pred.grasp_conf.numpy(), pred.positions.numpy()
            own_labels = labels if m.dense else labels_at(pts, contacts)
            stats[m.name].add(conf, own_labels, pts, contacts, ths, pred.seconds)
            stats[m.name].widths.append(selected_widths(pred, labels, gt_width, None if m.dense else tree))
            if not m.dense:
                spread, seconds = pred.spread_to(window[-1])
                stats[spread_name(m.name)].add(spread.numpy(), labels, newest, contacts, ths, pred.seconds + seconds)
            if scene is not None:
                objects = scene_objects(scene["object_ids"], scene["T_world_objs"])
                jobs.append(frame_job(objects, pred, scene["T_world_latest"], cfg.physics, cfg.seed, i))
                owners.append(m.name)
        yield "scenes", i + 1, n, None
    for k, (owner, res) in enumerate(zip(owners, iter_jobs(jobs, cfg.physics.sim, cfg.physics.workers),
                                         strict=True)):
        stats[owner].physics.append(res)
        yield "physics trials", k + 1, len(jobs), None
    results = summarize(stats, ths, bound, cfg, n, n_points, n_pos)
    results["test_objects"] = len(test_objects)
    for m in methods:  # a shipped temperature changes the confidences (ECE), not the rankings
        results["methods"][m.name]["temperature"] = float(getattr(m.model.heads, "temperature", 1.0))
    results["provenance"] = {"data": str(ds.root), "data_sha256": hash_dataset(ds.root), "seed": cfg.seed,
                             "scenes": n, "command": evaluate_command(cfg),
                             "generate_command": generate_command(ds.root), "data_format": data_format(ds.root),
                             "threads": torch.get_num_threads(),
                             "threads_used": sorted(set().union(*(m.threads_used for m in methods))),
                             "load_average": os.getloadavg()[0]}
    if cfg.consistency.enabled:
        table: dict = {}
        for done, total, table in consistency_rmse(ds, methods, min(cfg.consistency.scenes, n), cfg):  # noqa: B007
            yield "consistency", done, total, None
        results["consistency"] = table
    yield "done", n, n, results


def run_clutter_protocol(cfg: EvaluateConfig, methods: list[Method]) -> Iterator[tuple[str, int, int, dict | None]]:
    """VGN-style clutter removal with the held-out objects of the test data's library (``clutter.py``)."""
    from ..data.library import load_library
    from ..sim import object_parts
    from .clutter import ClutterRun, run_clutter

    root = cfg.data if cfg.data is not None else (generate_from_objects(cfg) if cfg.objects else generate_test_set(cfg))
    library = load_library(Path(root) / "objects", None if cfg.objects is not None else "test")
    parts_cfg = cfg.physics.parts

    def parts_of(obj):
        return object_parts(Path(root) / "objects" / f"{obj.object_id}.h5", obj.mesh, parts_cfg)

    dcfg = DatasetConfig(frames=cfg.clutter.frames, points_per_frame=cfg.points_per_frame, workspace=cfg.workspace,
                         seed=cfg.seed)
    run = ClutterRun(library, parts_of, dcfg, cfg.physics.sim, physics_ranking(cfg.physics))
    for stage, done, total, res in run_clutter(run, methods, cfg.clutter):
        if stage == "done":
            results = {"config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)), "protocol": "clutter",
                       "clutter": res, "provenance": {"data": str(root), "data_sha256": hash_dataset(root),
                                                      "seed": cfg.seed, "clutter_seed": cfg.clutter.seed,
                                                      "command": evaluate_command(cfg)}}
            yield "done", done, total, results
            return
        yield stage, done, total, None


def summarize(stats: dict[str, MethodStats], ths: np.ndarray, bound: np.ndarray, cfg: EvaluateConfig,
              n: int, n_points: int, n_pos: int) -> dict:
    from .metrics import average_precision_from_curve, bootstrap_ap, matched_ap, precision_recall, reference_method

    out = {"config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)), "frames": n,
           "scored_points": n_points, "positive_rate": n_pos / max(n_points, 1),
           "coverage_upper_bound": float(bound[0] / max(bound[1], 1)), "thresholds": ths.tolist(), "methods": {}}
    for name, s in stats.items():
        precision, recall = precision_recall(s.pr)
        coverage = s.cov[:, 0] / np.maximum(s.cov[:, 1], 1)
        t = np.array(s.times[cfg.warmup :] if len(s.times) > cfg.warmup else s.times)
        out["methods"][name] = {
            "ap": average_precision_from_curve(precision, recall),
            "positive_rate": float(s.pr[0, 2] / max(s.pr[0, 3], 1)),
            "ap_matched": matched_ap(s.pr, out["positive_rate"]),
            "precision": precision.tolist(), "recall": recall.tolist(), "coverage": coverage.tolist(),
            "time_mean_s": float(t.mean()), "time_std_s": float(t.std()), "time_n": len(t),
            "ece": expected_calibration_error(s.calib), "reliability": s.calib.tolist(),
        }
        if s.widths:
            out["methods"][name]["width"] = width_summary(s.widths)
        if s.physics:
            out["methods"][name]["physics"] = success_at_k(s.physics, cfg.physics.top_k)
    # kept as arrays (write_report saves them as frame_counts.npz): a later comparison of two runs on the
    # same frames (a clean and a noisy sensor) resamples both with one draw
    out["frame_counts"] = {k: np.stack(s.frame_pr) for k, s in stats.items() if s.frame_pr}
    out["ap_bootstrap"] = bootstrap_ap(out["frame_counts"], seed=cfg.seed,
                                       reference=reference_method(out["frame_counts"], n_points))
    return out
