"""Sensor consistency (paper Table I): the same scenes seen by two sensor models, compared cell by cell.

Each test trajectory is re-rendered noise-free and corrupted once by the structured-light model and once by
the underwater-stereo model (``tsgrasp.data.sensors``). Every method predicts on both; its newest-frame grasp
positions (the contact points, in the world frame) are binned into 0.03 m cells and the mean confidence per
cell is compared. **Cells seen by only one sensor count with confidence 0 for the other**: a grasp region
that one sensor supports and the other misses is exactly the inconsistency the table is about. The RMSE over
cells seen by both is reported beside it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from ..data.dataset import GraspDataset, make_example, poses_of
from ..data.render import RenderConfig, render_depth
from ..data.sensors import StructuredLightSensor, UnderwaterStereoSensor
from ..data.shards import read_trajectory
from ..geometry import PinholeCamera, transform_points


@dataclass(frozen=True)
class ConsistencyConfig:
    """The Table I experiment."""

    enabled: bool = True
    """Run it (it renders every scene twice more)."""
    scenes: int = 100
    """Scenes used, at most (the first of the evaluated ones)."""
    cell: float = 0.03
    """Cell edge for binning grasp positions, metres."""


def cell_means(positions_world: np.ndarray, conf: np.ndarray, cell: float) -> dict[tuple, float]:
    """Mean confidence per occupied cell, keyed by integer cell index."""
    keys = np.floor(positions_world / cell).astype(np.int64)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    sums = np.bincount(inv.reshape(-1), weights=conf, minlength=len(uniq))
    counts = np.bincount(inv.reshape(-1), minlength=len(uniq))
    return {tuple(k): s / c for k, s, c in zip(uniq.tolist(), sums, counts, strict=True)}


def rmse_between(a: dict[tuple, float], b: dict[tuple, float]) -> tuple[float, float, int, int]:
    """RMSE over the union of cells (a missing cell counts 0), RMSE over shared cells, and the two counts."""
    union = set(a) | set(b)
    shared = set(a) & set(b)
    du = np.array([a.get(k, 0.0) - b.get(k, 0.0) for k in union])
    ds = np.array([a[k] - b[k] for k in shared])
    r_union = float(np.sqrt((du**2).mean())) if len(du) else float("nan")
    r_shared = float(np.sqrt((ds**2).mean())) if len(ds) else float("nan")
    return r_union, r_shared, len(union), len(shared)


def sensor_examples(ds: GraspDataset, i: int, seed: int) -> dict[str, dict]:
    """Example ``i`` re-rendered through both sensor models (same trajectory, same scene)."""
    path, scene_key, traj_key, start = ds.index[i]
    rec = read_trajectory(ds._file(path), scene_key, traj_key, slice(start, start + ds.cfg.frames))
    mesh = ds.scene_mesh_of(rec)
    h, w = rec["depth"].shape[1:]
    cam = PinholeCamera.from_matrix(rec["K"], w, h)
    clean = np.stack([render_depth(mesh, cam, T, RenderConfig().z_max) for T in rec["T_world_cams"]])
    out = {}
    sensors = {"structured-light": StructuredLightSensor(), "underwater-stereo": UnderwaterStereoSensor()}
    for name, sensor in sensors.items():
        rng = np.random.default_rng([seed, i, len(name)])
        depth = np.stack([sensor.apply(d, rng) for d in clean])
        out[name] = make_example({**rec, "depth": depth}, ds.cfg, np.random.default_rng([seed, i]))
    return out


def consistency_rmse(ds: GraspDataset, methods: list, n: int, cfg) -> Iterator[tuple[int, int, dict]]:
    """Yields progress; the final item carries ``{method: {rmse, rmse_shared, cells, shared_cells}}``."""
    per_method: dict[str, list[dict]] = {m.name: [] for m in methods}
    for i in range(n):
        exs = sensor_examples(ds, i, cfg.seed)
        for m in methods:
            cells = {}
            for sensor, ex in exs.items():
                window = [ex["points"][t][ex["point_valid"][t]] for t in range(len(ex["points"]))]
                pred = m.predict(window, torch.Generator().manual_seed(cfg.seed + i), poses_of(ex))
                world = transform_points(ex["T_world_latest"].double().numpy(), pred.positions.double().numpy())
                cells[sensor] = cell_means(world, pred.grasp_conf.double().numpy(), cfg.consistency.cell)
            per_method[m.name].append(cells)
        yield i + 1, n, {}
    table = {}
    for name, scenes in per_method.items():
        # pool cells over scenes (keys are scene-local, so prefix them with the scene number)
        a = {(s, *k): v for s, c in enumerate(scenes) for k, v in c["structured-light"].items()}
        b = {(s, *k): v for s, c in enumerate(scenes) for k, v in c["underwater-stereo"].items()}
        r, r_shared, n_union, n_shared = rmse_between(a, b)
        table[name] = {"rmse": r, "rmse_shared": r_shared, "cells": n_union, "shared_cells": n_shared}
    yield n, n, table
