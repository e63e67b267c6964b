"""One test frame scored for every method, as a record of plain arrays (``resume.FrameCache`` keeps it), and the
per-method sums the report is made from.

A frame's record holds, for each entry of the evaluation (each method, and each sparse method's nearest-neighbour
spread, in ``names`` order, ``e<k>_...``): its precision-recall, coverage and calibration counts, its time, the
widths of its selected positive grasps, and the world poses (and openings) of the grasps its physics trials will
execute; and for the frame: the coverage bound, point and positive counts, and the scene's object ids and poses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..data.dataset import GraspDataset, poses_of
from ..data.shards import read_scene_objects
from ..stream.selection import SelectionConfig
from .methods import Method, Prediction
from .metrics import calibration_counts, coverage_counts, coverage_upper_bound, labels_at, pr_counts
from .physics import PhysicsEvalConfig, job_grasps

CALIBRATION_BINS = 10


@dataclass
class MethodStats:
    pr: np.ndarray
    cov: np.ndarray
    times: list[float] = field(default_factory=list)
    calib: np.ndarray = field(default_factory=lambda: np.zeros((CALIBRATION_BINS, 3)))
    physics: list = field(default_factory=list)
    widths: list = field(default_factory=list)
    """Per frame ``(2, n)``: predicted and ground-truth width of the selected grasps at positive points."""
    frame_pr: list = field(default_factory=list)
    """Per frame its own ``pr_counts`` (the bootstrap intervals resample them)."""


def spread_name(name: str) -> str:
    """The entry of a sparse method's confidences spread to every point by nearest neighbour."""
    return f"{name} (nn-spread)"


def entry_names(methods: list[Method]) -> list[str]:
    """The evaluation's entries: every method, then each sparse method's nearest-neighbour spread."""
    return [m.name for m in methods] + [spread_name(m.name) for m in methods if not m.dense]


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


def scene_of(ds: GraspDataset, i: int) -> dict:
    """Object ids and world poses of example ``i``'s scene, and its newest camera pose (float64); reads no
    depth (the example itself was read already)."""
    path, scene_key, traj_key, start = ds.index[i]
    g = ds._file(path)[scene_key]
    newest = g[traj_key]["T_world_cams"][start + ds.cfg.frames - 1]
    return {**read_scene_objects(g), "T_world_latest": np.asarray(newest, dtype=np.float64)}


def window_of(example: dict) -> list[torch.Tensor]:
    return [example["points"][t][example["point_valid"][t]] for t in range(len(example["points"]))]


def frame_counts(conf: np.ndarray, labels: np.ndarray, points: np.ndarray, contacts: np.ndarray,
                 ths: np.ndarray, seconds: float) -> dict[str, np.ndarray]:
    """One entry's scores on one frame."""
    return {"pr": pr_counts(conf, labels, ths), "cov": coverage_counts(points, conf, contacts, ths),
            "calib": calibration_counts(conf, labels, CALIBRATION_BINS), "seconds": np.float64(seconds)}


def score_frame(ds: GraspDataset, i: int, methods: list[Method], ths: np.ndarray, ranking: SelectionConfig,
                physics: PhysicsEvalConfig | None, seed: int) -> dict[str, np.ndarray]:
    """Every method's predictions on test example ``i``, scored (the module docstring lists the record)."""
    ex = ds[i]
    window = window_of(ex)
    labels = ex["labels"][-1][ex["point_valid"][-1]].numpy()
    newest = window[-1].numpy()
    gt_width = ex["width"][-1][ex["point_valid"][-1]].numpy()
    tree = cKDTree(newest) if not all(m.dense for m in methods) else None  # sparse methods' point matching
    contacts = ex["contacts"].numpy()
    scene = scene_of(ds, i)
    record = {"bound": np.asarray(coverage_upper_bound(newest, contacts), np.int64),
              "n_points": np.int64(len(labels)), "n_pos": np.int64(labels.sum()),
              "object_ids": np.array([str(o) for o in scene["object_ids"]]),
              "T_world_objs": np.asarray(scene["T_world_objs"], np.float64)}
    names = entry_names(methods)
    poses = poses_of(ex)

    def put(name: str, scores: dict[str, np.ndarray]) -> None:
        record.update({f"e{names.index(name)}_{k}": v for k, v in scores.items()})

    for m in methods:
        pred = m.predict(window, torch.Generator().manual_seed(seed + i), poses, ranking, scene["T_world_latest"])
        conf, pts = pred.grasp_conf.numpy(), pred.positions.numpy()
        put(m.name, frame_counts(conf, labels if m.dense else labels_at(pts, contacts), pts, contacts, ths,
                                 pred.seconds))
        put(m.name, {"widths": selected_widths(pred, labels, gt_width, None if m.dense else tree)})
        if not m.dense:
            spread, seconds = pred.spread_to(window[-1])
            put(spread_name(m.name), frame_counts(spread.numpy(), labels, newest, contacts, ths,
                                                  pred.seconds + seconds))
        if physics is not None:
            grasps, openings = job_grasps(pred, scene["T_world_latest"], physics)
            put(m.name, {"grasps": grasps, **({} if openings is None else {"openings": openings})})
    return record


def add_record(stats: dict[str, MethodStats], names: list[str], record: dict[str, np.ndarray]) -> None:
    """Sum one frame's record into the per-entry statistics."""
    for k, name in enumerate(names):
        s = stats[name]
        s.pr += record[f"e{k}_pr"]
        s.frame_pr.append(record[f"e{k}_pr"])
        s.cov += record[f"e{k}_cov"]
        s.calib += record[f"e{k}_calib"]
        s.times.append(float(record[f"e{k}_seconds"]))
        if f"e{k}_widths" in record:
            s.widths.append(record[f"e{k}_widths"])
