"""``GraspDataset``: N-frame examples from generated shards, in the newest camera frame (paper Eq. 5).

Each item is a dict of tensors (``T`` frames, ``P`` points per frame, ``W`` scene grasps):

- ``points (T, P, 3)`` float32, every frame's points expressed in the newest camera frame;
- ``point_valid (T, P)`` bool, False for padding rows when a frame had fewer than ``P`` points;
- ``labels (T, P)`` bool, ``grasp_index (T, P)`` int64, ``width (T, P)`` float32 (``labels.py``);
- ``grasps (W, 4, 4)`` and ``contacts (W, 2, 3)`` positive scene grasps in the newest camera frame;
- ``T_world_cams (T, 4, 4)``, and ``T_world_latest (4, 4)``.

Point sampling is seeded by ``(seed, index)``, so the same item is identical on every read. With
``fresh_trajectories`` the stored scene is re-rendered along a new random orbit in every epoch instead, as
the original trained (rendering is cheap next to a training step); the orbit is seeded by ``(seed, epoch,
index)`` (the trainer calls :meth:`GraspDataset.set_epoch`), so a resumed run sees the same views.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from ..files import resolve_inside
from ..geometry import (
    ApproachConfig,
    OrbitConfig,
    PinholeCamera,
    angular_spacing,
    invert,
    points_to_latest_frame,
    sample_approach,
    sample_orbit,
    transform_points,
)
from ..geometry.boxes import in_box
from .labels import label_points
from .mix import view_target
from .render import RenderConfig, render_trajectory, sample_points
from .sensors import NOISE_SENSORS, SENSORS
from .shards import data_set_shards, list_examples, open_h5, read_trajectory


@dataclass(frozen=True)
class DatasetConfig:
    """How examples are cut from the stored trajectories."""

    frames: int = 4
    """Frames per example (a sliding window over each stored trajectory; 1 gives one example per frame)."""
    points_per_frame: int = 45000
    """Points kept per frame (paper: 45 000)."""
    label_radius: float = 0.005
    """A point is positive within this distance of a contact, metres."""
    fresh_trajectories: bool = False
    """Render a new random orbit of the stored scene in every epoch (seeded by seed, epoch and index)."""
    seed: int = 0
    """Seed of point sampling and of fresh trajectories."""
    sensor: Literal["none", "structured-light", "underwater-stereo", "wrist-fingers", "random"] = "none"
    """Augment with a sensor model (``sensors.py``): applied to the clean render with fresh trajectories,
    else on top of the stored depth; ``random`` draws none or one of the noisy models per example (equal
    odds)."""
    workspace: tuple[float, float, float, float, float, float] | None = None
    """Keep only points inside this world box (x_min, y_min, z_min, x_max, y_max, z_max) before sampling."""

    def __post_init__(self) -> None:
        if self.sensor not in ("none", "random") and self.sensor not in SENSORS:
            raise ValueError(f"sensor must be 'none', 'random' or one of {sorted(SENSORS)}, got {self.sensor!r}")
        if self.frames < 1 or self.points_per_frame < 1:
            raise ValueError(f"frames and points_per_frame must be >= 1, got {self.frames}, {self.points_per_frame}")
        ws = self.workspace
        if ws is not None and (len(ws) != 6 or any(lo >= hi for lo, hi in zip(ws[:3], ws[3:], strict=True))):
            raise ValueError(f"workspace must be (x_min, y_min, z_min, x_max, y_max, z_max), got {self.workspace}")


class GraspDataset(Dataset):
    """Examples of one split of a generated data set directory."""

    def __init__(self, root: Path, split: str | None = "train", cfg: DatasetConfig = DatasetConfig(),
                 render: RenderConfig = RenderConfig(), orbit: OrbitConfig = OrbitConfig(),
                 wrist: ApproachConfig = ApproachConfig()) -> None:
        self.root, self.split, self.cfg, self.render, self.orbit = Path(root), split, cfg, render, orbit
        self.wrist = wrist
        shards = data_set_shards(self.root)
        self.index: list[tuple[Path, str, str, int]] = []
        self.tags: list[dict[str, str]] = []
        """Per example: its ``split``, ``scene_type`` and ``trajectory`` kind (to split results by them)."""
        for path in shards:
            for scene_key, traj_key, n, tags in list_examples(path, split, with_tags=True):
                if n < cfg.frames:
                    raise ValueError(f"{path}:{scene_key}/{traj_key} has {n} frames, fewer than frames={cfg.frames}")
                self.index += [(path, scene_key, traj_key, start) for start in range(n - cfg.frames + 1)]
                self.tags += [tags] * (n - cfg.frames + 1)
        self._files: dict[Path, h5py.File] = {}
        self._meshes = None
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Select the fresh trajectories of ``epoch`` (no effect without ``fresh_trajectories``)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.index)

    def _file(self, path: Path) -> h5py.File:
        if path not in self._files:  # opened lazily so each DataLoader worker gets its own handle
            self._files[path] = open_h5(path)
        return self._files[path]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not 0 <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} examples")
        path, scene_key, traj_key, start = self.index[i]
        rec = read_trajectory(self._file(path), scene_key, traj_key, slice(start, start + self.cfg.frames))
        rng = np.random.default_rng([self.cfg.seed, i])
        if self.cfg.fresh_trajectories:
            rng = np.random.default_rng([self.cfg.seed, 2, self.epoch, i])
        sensor = pick_sensor(self.cfg.sensor, rng)
        if self.cfg.fresh_trajectories:
            render = dataclasses.replace(self.render, noise_std=0.0) if sensor is not None else self.render
            if rec["trajectory"] == "wrist":  # a wrist view is re-drawn as a wrist view, with its camera
                target = view_target(rec["T_world_objs"], rng)
                rec["T_world_cams"] = sample_approach(self.cfg.frames, rng, target, self.wrist)
                render = dataclasses.replace(render, fov_y_deg=self.wrist.fov_y_deg)
            else:
                rec["T_world_cams"] = sample_orbit(self.cfg.frames, rng, self.orbit)
            rec["K"] = render.camera.K
            rec["depth"] = render_trajectory(self.scene_mesh_of(rec), rec["T_world_cams"], rng, render)
        if sensor is not None:
            rec["depth"] = np.stack([sensor.apply(d, rng) for d in rec["depth"]])
        return make_example(rec, self.cfg, rng)

    def scene_mesh_of(self, rec: dict):
        """World-frame mesh (objects + table) of the scene a record belongs to, from the object library."""
        import trimesh

        from .library import load_library_object
        from .scenes import SceneConfig, table_mesh

        if self._meshes is None:
            self._meshes = {}
        parts = []
        for oid, T in zip(rec["object_ids"], rec["T_world_objs"], strict=True):
            if oid not in self._meshes:
                path = resolve_inside(self.root / "objects", f"{oid}.h5", f"{self.root}/shards: object_ids")
                self._meshes[oid] = load_library_object(path).mesh
            parts.append(self._meshes[oid].copy().apply_transform(T))
        fixtures = [rec["bin"].mesh()] if rec.get("bin") is not None else []
        return trimesh.util.concatenate([*parts, *fixtures, table_mesh(SceneConfig())])


def pick_sensor(name: str, rng: np.random.Generator):
    """The sensor model of ``DatasetConfig.sensor`` for one example (``random``: none or a noisy one)."""
    if name == "random":
        name = (["none", *NOISE_SENSORS])[int(rng.integers(len(NOISE_SENSORS) + 1))]
    return SENSORS[name]() if name != "none" else None


def make_example(rec: dict, cfg: DatasetConfig, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    """Turn one trajectory record (depth frames, poses, scene grasps) into a training example."""
    depth, T_world_cams = rec["depth"], rec["T_world_cams"]
    cam = PinholeCamera.from_matrix(rec["K"], depth.shape[2], depth.shape[1])
    clouds = [cam.depth_to_points(d) for d in depth]
    if cfg.workspace is not None:
        clouds = [crop_to_box(c, T, cfg.workspace) for c, T in zip(clouds, T_world_cams, strict=True)]
    sampled = [sample_points(c, cfg.points_per_frame, rng) for c in clouds]
    points_cam = np.stack([p for p, _ in sampled]).astype(np.float64)
    points = points_to_latest_frame(points_cam, T_world_cams)
    T_latest_world = invert(T_world_cams[-1])
    grasps = T_latest_world @ rec["grasps"]
    contacts = transform_points(T_latest_world, rec["contacts"].reshape(-1, 3)).reshape(-1, 2, 3)
    labels = label_points(points, contacts, cfg.label_radius)
    return {
        "points": torch.from_numpy(points.astype(np.float32)),
        "point_valid": torch.from_numpy(np.stack([v for _, v in sampled])),
        "labels": torch.from_numpy(labels.positive),
        "grasp_index": torch.from_numpy(labels.grasp_index),
        "width": torch.from_numpy(labels.width),
        "grasps": torch.from_numpy(grasps.astype(np.float32)),
        "contacts": torch.from_numpy(contacts.astype(np.float32)),
        "T_world_cams": torch.from_numpy(T_world_cams.astype(np.float32)),
        "T_world_latest": torch.from_numpy(T_world_cams[-1].astype(np.float32)),
    }


Span = tuple[float, float]
VIEW_QUANTILES: Span = (0.02, 0.98)
"""The quantiles across training frames a record's ``views`` spans are taken at."""


def view_ranges(ds: GraspDataset, examples: int, quantiles: Span = VIEW_QUANTILES) -> Span:
    """The span of the newest frames' median point ranges (metres from the camera) over the first ``examples``
    examples of ``ds``, as the ``quantiles`` across frames: the views a model trained on ``ds`` has seen (a
    model record's ``views``, checked by the streaming detector)."""
    return newest_frame_spans(ds, examples, quantiles, "view_ranges", median_range)[0]


def median_range(points: np.ndarray) -> float:
    """Median distance of a newest frame's points ``(P, 3)`` from its camera (the origin of the window's frame)."""
    return float(np.median(np.linalg.norm(points, axis=1)))


def view_spacings(ds: GraspDataset, examples: int, quantiles: Span = VIEW_QUANTILES) -> Span:
    """The span of the newest frames' :func:`~tsgrasp.geometry.camera.angular_spacing` (radians) over the first
    ``examples`` examples of ``ds``, as the ``quantiles`` across frames: how densely the frames a model trained
    on ``ds`` sampled the scene (a model record's ``views``; the streaming detector warns on much sparser ones)."""
    return newest_frame_spans(ds, examples, quantiles, "view_spacings", angular_spacing)[0]


def newest_frame_spans(ds: GraspDataset, examples: int, quantiles: Span, name: str, *measures) -> list[Span]:
    """For each of ``measures`` (``measure(points (P, 3)) -> float``), the ``quantiles`` of it over the newest
    frames of the first ``examples`` examples, read once for all of them (frames where a measure is not finite,
    e.g. with no points, are left out of that measure's span)."""
    if len(ds) == 0:
        raise ValueError(f"{name}: the data set split is empty")
    values: list[list[float]] = [[] for _ in measures]
    for i in range(min(examples, len(ds))):
        ex = ds[i]
        newest = ex["points"][-1][ex["point_valid"][-1]].numpy()
        for out, measure in zip(values, measures, strict=True):
            value = measure(newest) if len(newest) else math.nan
            if math.isfinite(value):
                out.append(value)
    if not all(values):
        raise ValueError(f"{name}: no example's newest frame has valid points to measure")
    return [tuple(float(q) for q in np.quantile(v, quantiles)) for v in values]


def poses_of(example: dict) -> list[np.ndarray]:
    """``T_latest_i = inv(T_world_latest) @ T_world_i (4, 4)`` of every frame of an example, float64."""
    T_world = example["T_world_cams"].double().numpy()
    return list(np.linalg.inv(T_world[-1]) @ T_world)


def crop_to_box(points_cam: np.ndarray, T_world_cam: np.ndarray, box: tuple[float, ...]) -> np.ndarray:
    """Camera-frame points whose world position lies inside ``box`` (x/y/z minima, then maxima)."""
    return points_cam[in_box(transform_points(T_world_cam, points_cam), box)]


RAGGED_KEYS = ("grasps", "contacts")


def collate(batch: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor | list[torch.Tensor]]:
    """Stack fixed-size fields; keep per-scene grasp sets (``W`` differs) as lists."""
    return {k: [b[k] for b in batch] if k in RAGGED_KEYS else torch.stack([b[k] for b in batch]) for k in batch[0]}
