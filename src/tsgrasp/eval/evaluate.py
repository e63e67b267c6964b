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

from ..data.dataset import DatasetConfig, GraspDataset
from ..data.library import LibraryConfig
from ..data.sensors import SensorName
from ..precision import Precision, check_precision, resolve_precision
from ..sim import SceneObjects
from ..threads import ThreadPolicy
from ..train.presets import TABLETOP_WORKSPACE
from ..versions import made_with
from .clutter import ClutterConfig
from .consistency import ConsistencyConfig, consistency_rmse
from .methods import Method, check_window_suffix, parse_method_name
from .metrics import expected_calibration_error, thresholds
from .physics import PhysicsEvalConfig, frame_job, physics_ranking, success_at_k
from .provenance import command_for, data_format, data_made_with, generate_command, hash_dataset
from .resume import CACHE_DIR, FrameCache, evaluation_key
from .scoring import MethodStats, add_record, entry_names, score_frame, width_summary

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
    measures what the older frames add (``methods.Method.still``); ``NAME@newestK`` on the newest K frames only, as
    in a stream's first pushes (``methods.Method.newest``), ``NAME@padK`` on them padded as the detector pads a
    filling window."""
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
    resume: bool = True
    """Go on from the frames and physics trials a killed run with the same settings left in OUT/.frames
    (``eval/resume.py``); --no-resume scores every frame again."""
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


def load_methods(names: tuple[str, ...], loader: Callable[[str], torch.nn.Module] | None = None,
                 precision: Precision = "fp32", threads: int | str = "auto") -> list[Method]:
    from ..model.pretrained import load_pretrained

    loader = loader or load_pretrained
    parsed = [(n, *parse_method_name(n)) for n in names]
    models = [(n, loader(base), still, newest, pad) for n, base, still, newest, pad in parsed]
    for n, m, *_ in models:
        check_window_suffix(n, m.cfg.frames)
    return [Method(n, m, dtype=resolve_precision(precision, next(m.parameters()).device), threads=threads,
                   still=still, newest=newest, pad=pad) for n, m, still, newest, pad in models]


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


def run_evaluation(cfg: EvaluateConfig, methods: list[Method]) -> Iterator[tuple[str, int, int, dict | None]]:
    """Evaluate; yields ``(stage, done, total, result)`` progress, the last item carrying the results dict. The
    scored frames and physics trials are kept in ``cfg.out/.frames`` as they are made (``resume.py``), so a rerun
    of a killed evaluation with the same settings goes on where it stopped."""
    from ..sim import iter_jobs

    if cfg.protocol == "clutter":
        yield from run_clutter_protocol(cfg, methods)
        return
    ds = dataset_for(cfg)
    n = min(cfg.scenes, len(ds))
    ths = thresholds(cfg.n_thresholds)
    names = entry_names(methods)
    stats = {k: MethodStats(np.zeros((len(ths), 4), np.int64), np.zeros((len(ths), 2), np.int64)) for k in names}
    scene_objects = SceneObjects(ds.root, cfg.physics.parts) if cfg.physics.enabled else None
    data_sha256 = hash_dataset(ds.root)
    cache = FrameCache(cfg.out / CACHE_DIR, evaluation_key(cfg, methods, data_sha256), fresh=not cfg.resume)
    jobs, owners = [], []
    bound = np.zeros(2, np.int64)
    n_points = n_pos = resumed = 0
    test_objects: set[str] = set()
    ranking = physics_ranking(cfg.physics)
    for i in range(n):
        record = cache.load_frame(i)
        resumed += record is not None
        if record is None:
            record = score_frame(ds, i, methods, ths, ranking, cfg.physics if cfg.physics.enabled else None, cfg.seed)
            cache.save_frame(i, record)
        add_record(stats, names, record)
        bound += record["bound"]
        n_points += int(record["n_points"])
        n_pos += int(record["n_pos"])
        test_objects.update(str(o) for o in record["object_ids"])
        if scene_objects is not None:
            objects = scene_objects([str(o) for o in record["object_ids"]], record["T_world_objs"])
            for m in methods:
                k = names.index(m.name)
                jobs.append(frame_job(objects, record[f"e{k}_grasps"], record.get(f"e{k}_openings"), cfg.seed, i))
                owners.append(m.name)
        yield "scenes", i + 1, n, None
    trials = [cache.load_trials(k) for k in range(len(jobs))]
    todo = [k for k, t in enumerate(trials) if t is None]
    for done, (k, res) in enumerate(zip(todo, iter_jobs([jobs[k] for k in todo], cfg.physics.sim,
                                                         cfg.physics.workers), strict=True)):
        cache.save_trials(k, res)
        trials[k] = res
        yield "physics trials", len(jobs) - len(todo) + done + 1, len(jobs), None
    for owner, res in zip(owners, trials, strict=True):
        stats[owner].physics.append(res)
    results = summarize(stats, ths, bound, cfg, n, n_points, n_pos)
    results["test_objects"] = len(test_objects)
    for m in methods:  # a shipped temperature changes the confidences (ECE), not the rankings
        results["methods"][m.name]["temperature"] = float(getattr(m.model.heads, "temperature", 1.0))
    results["provenance"] = {"data": str(ds.root), "data_sha256": data_sha256, "seed": cfg.seed,
                             "scenes": n, "command": evaluate_command(cfg),
                             "generate_command": generate_command(ds.root), "data_format": data_format(ds.root),
                             "threads": torch.get_num_threads(),
                             "threads_used": sorted(set().union(*(m.threads_used for m in methods))),
                             "load_average": os.getloadavg()[0], "versions": made_with(),
                             "data_made_with": data_made_with(ds.root),
                             "resumed_frames": resumed, "resumed_trials": len(jobs) - len(todo)}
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
