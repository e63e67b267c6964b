"""Clutter removal in physics (VGN's protocol): grasp success rate and percent of objects cleared.

A scene of 5–10 held-out objects is built — ``packed``: placed upright at stable poses without overlap on a
0.3 × 0.3 m area; ``pile``: dropped at random orientations onto it and settled in MuJoCo. Then, until the
table is clear, two attempts in a row have failed, or ``max_attempts`` were made:

1. the camera observes along a short orbit of ``frames`` views (the training distribution, Eqs. 7–9) of
   the current state; TSGrasp-4 gets the whole window, TSGrasp-1 and Contact-GraspNet the newest frame;
2. the most confident grasp of the streaming selection is executed (``sim.trial``), ranked with the hand
   and the fitted table check unless turned off (``ClutterRun.ranking``, ``physics.physics_ranking``);
3. a held object is removed; every object stays where the attempt left it (pushed objects stay pushed),
   and objects that left the table are removed without counting as cleared.

Every method starts from the same scenes and observes along the same orbits (seeded by scene and attempt).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
import trimesh

from ..data.dataset import DatasetConfig, make_example, poses_of
from ..data.layouts import check_counts
from ..data.render import RenderConfig, render_trajectory
from ..data.scenes import LibraryObject, SceneConfig, place_objects, table_mesh
from ..geometry import OrbitConfig, sample_orbit
from ..sim import GraspSimulator, SimConfig, SimObject
from ..stream.selection import SelectionConfig
from .methods import Method


@dataclass(frozen=True)
class ClutterConfig:
    """Clutter-removal runs."""

    scenes: int = 50
    """Scenes per method."""
    scene_type: Literal["packed", "pile"] = "packed"
    """packed: objects upright at stable poses, apart; pile: dropped onto each other and settled."""
    objects_range: tuple[int, int] = (5, 10)
    """Fewest and most objects per scene."""
    area: tuple[float, float] = (0.3, 0.3)
    """Area the objects are placed on or dropped over, metres (VGN's 0.3 m workspace)."""
    max_attempts: int = 15
    """Attempts per scene at most."""
    max_failures: int = 2
    """Stop after this many failed attempts in a row."""
    frames: int = 4
    """Views per observation (each method uses the newest N of them)."""
    seed: int = 0
    """Seed of the scenes and orbits."""

    def __post_init__(self) -> None:
        check_counts(self.objects_range)
        if self.scenes < 1 or self.max_attempts < 1 or self.max_failures < 1 or self.frames < 1:
            raise ValueError("scenes, max_attempts, max_failures and frames must be >= 1")


@dataclass
class Pile:
    """The objects still on the table and their world poses."""

    objects: list[LibraryObject]
    poses: list[np.ndarray]
    parts: list[list[np.ndarray]]

    def sim_objects(self) -> list[SimObject]:
        return [SimObject(f"{o.object_id}#{i}", p, T)
                for i, (o, p, T) in enumerate(zip(self.objects, self.parts, self.poses, strict=True))]

    def keep(self, mask: np.ndarray, poses: np.ndarray) -> None:
        self.objects = [o for o, k in zip(self.objects, mask, strict=True) if k]
        self.parts = [p for p, k in zip(self.parts, mask, strict=True) if k]
        self.poses = [T for T, k in zip(poses, mask, strict=True) if k]

    def mesh(self) -> trimesh.Trimesh:
        parts = [o.mesh.copy().apply_transform(T) for o, T in zip(self.objects, self.poses, strict=True)]
        return trimesh.util.concatenate([*parts, table_mesh(SceneConfig())])


def on_table(poses: np.ndarray, table_size: tuple[float, float, float]) -> np.ndarray:
    """Objects whose centre is still above the table top's rectangle."""
    hx, hy = table_size[0] / 2, table_size[1] / 2
    return (np.abs(poses[:, 0, 3]) < hx) & (np.abs(poses[:, 1, 3]) < hy) & (poses[:, 2, 3] > -0.01)


def make_pile(library: list[LibraryObject], parts_of, cfg: ClutterConfig, sim_cfg: SimConfig,
              index: int) -> Pile:
    """Scene ``index``: objects drawn from ``library`` and placed (packed) or dropped (pile)."""
    rng = np.random.default_rng([cfg.seed, 71, index])
    n = int(rng.integers(cfg.objects_range[0], cfg.objects_range[1] + 1))
    chosen = [library[i] for i in rng.choice(len(library), size=n, replace=len(library) < n)]
    if cfg.scene_type == "packed":
        placed, poses = place_objects(chosen, rng, SceneConfig(support_size=cfg.area, min_objects=1))
        return Pile(placed, list(poses), [parts_of(o) for o in placed])
    poses = []
    for k in range(len(chosen)):
        T = np.eye(4)
        T[:3, :3] = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
        T[:2, 3] = rng.uniform(-0.5, 0.5, 2) * np.asarray(cfg.area)
        T[2, 3] = 0.12 + 0.1 * k  # above everything dropped before it
        poses.append(T)
    pile = Pile(chosen, poses, [parts_of(o) for o in chosen])
    sim = GraspSimulator(pile.sim_objects(), sim_cfg)
    sim.step(1.5 + 0.1 * n)
    settled = sim.object_poses()
    pile.keep(on_table(settled, sim_cfg.table_size), settled)
    return pile


def observe(pile: Pile, method_frames: int, cfg: ClutterConfig, dcfg: DatasetConfig, scene: int,
            attempt: int) -> tuple[list[torch.Tensor], np.ndarray]:
    """Render the pile along a fresh orbit; the method's window (newest camera frame), T_world_latest and the
    window's T_latest_i."""
    rng = np.random.default_rng([cfg.seed, 73, scene, attempt])
    T_world_cams = sample_orbit(cfg.frames, rng, OrbitConfig())
    depth = render_trajectory(pile.mesh(), T_world_cams, rng, RenderConfig())
    rec = {"depth": depth, "T_world_cams": T_world_cams, "K": RenderConfig().camera.K,
           "grasps": np.zeros((0, 4, 4)), "contacts": np.zeros((0, 2, 3))}
    ex = make_example(rec, dcfg, rng)
    window = [ex["points"][t][ex["point_valid"][t]] for t in range(len(ex["points"]))]
    return window[-method_frames:], T_world_cams[-1], poses_of(ex)[-method_frames:]


def clear_scene(method: Method, pile: Pile, cfg: ClutterConfig, dcfg: DatasetConfig, sim_cfg: SimConfig,
                scene: int, ranking: SelectionConfig | None = None) -> dict:
    """Run one method on one scene until clear; returns attempts, successes, objects cleared, what each
    attempt ended as (``sim.OUTCOMES``, or ``no_grasp`` where the selection returned nothing) and each
    attempt's record (``trials``: outcome, objects left, grasps the selection returned, the executed grasp's
    confidence and predicted width)."""
    total, attempts, successes, cleared, failures = len(pile.objects), 0, 0, 0, 0
    trials: list[dict] = []
    while pile.objects and attempts < cfg.max_attempts and failures < cfg.max_failures:
        window, T_world_latest, poses = observe(pile, method.frames, cfg, dcfg, scene, attempts)
        pred = method.predict(window, torch.Generator().manual_seed(cfg.seed + 1000 * scene + attempts), poses,
                              ranking, T_world_latest)
        attempts += 1
        trial = {"objects": len(pile.objects), "candidates": len(pred.selected)}
        trials.append(trial)
        if len(pred.selected) == 0:
            failures += 1
            trial["outcome"] = "no_grasp"
            continue
        best = int(pred.selected[0])
        T_world_grasp = T_world_latest @ pred.poses[best].double().numpy()
        sim = GraspSimulator(pile.sim_objects(), sim_cfg)
        res = sim.trial(T_world_grasp, seed=cfg.seed, index=1000 * scene + attempts)
        trial.update(outcome=res.outcome, conf=float(pred.grasp_conf[best]), width=float(pred.widths[best]))
        poses = sim.object_poses()
        keep = on_table(poses, sim_cfg.table_size)
        if res.success:
            keep[res.held_object] = False
            successes, cleared, failures = successes + 1, cleared + 1, 0
        else:
            failures += 1
        pile.keep(keep, poses)
    return {"objects": total, "attempts": attempts, "successes": successes, "cleared": cleared,
            "outcomes": dict(sorted(Counter(t["outcome"] for t in trials).items())), "trials": trials}


#: Confidence bins of the executed grasps in the clutter summary (fixed, so methods compare bin by bin).
CONFIDENCE_BINS = (0.0, 0.25, 0.5, 1.0)


def by_confidence(per_scene: list[dict]) -> list[dict]:
    """Executed attempts and the held ones per ``CONFIDENCE_BINS`` bin of the executed grasp's confidence."""
    executed = [t for s in per_scene for t in s.get("trials", []) if "conf" in t]
    out = []
    for lo, hi in zip(CONFIDENCE_BINS[:-1], CONFIDENCE_BINS[1:], strict=True):
        inside = [t for t in executed if lo <= t["conf"] < hi or (hi == CONFIDENCE_BINS[-1] and t["conf"] == hi)]
        held = sum(t["outcome"] == "held" for t in inside)
        out.append({"low": lo, "high": hi, "attempts": len(inside), "held": held})
    return out


def summarize_clutter(per_scene: list[dict]) -> dict:
    attempts = sum(s["attempts"] for s in per_scene)
    return {
        "scenes": len(per_scene), "attempts": attempts, "successes": sum(s["successes"] for s in per_scene),
        "objects": sum(s["objects"] for s in per_scene), "cleared": sum(s["cleared"] for s in per_scene),
        "success_rate": sum(s["successes"] for s in per_scene) / max(attempts, 1),
        "percent_cleared": 100.0 * sum(s["cleared"] for s in per_scene) / max(sum(s["objects"] for s in per_scene), 1),
        "outcomes": dict(sorted(sum((Counter(s.get("outcomes", {})) for s in per_scene), Counter()).items())),
        "by_confidence": by_confidence(per_scene),
        "per_scene": per_scene,
    }


@dataclass
class ClutterRun:
    """Inputs shared by every method's run: the held-out library and how its parts are loaded."""

    library: list[LibraryObject]
    parts_of: object
    dcfg: DatasetConfig
    sim: SimConfig = field(default_factory=SimConfig)
    ranking: SelectionConfig | None = None
    """The selection whose first grasp is executed; None: each method's own (no hand check)."""


def run_clutter(run: ClutterRun, methods: list[Method], cfg: ClutterConfig):
    """Yields ``("clutter", done, total, None)`` progress, then ``("done", ..., {method: summary})``."""
    if not run.library:
        raise ValueError("clutter removal needs held-out objects, but the test split of the library is empty")
    total = cfg.scenes * len(methods)
    out: dict[str, list[dict]] = {m.name: [] for m in methods}
    done = 0
    for s in range(cfg.scenes):
        for m in methods:
            pile = make_pile(run.library, run.parts_of, cfg, run.sim, s)
            out[m.name].append(clear_scene(m, pile, cfg, run.dcfg, run.sim, s, run.ranking))
            done += 1
            yield "clutter", done, total, None
    yield "done", total, total, {name: summarize_clutter(v) for name, v in out.items()}
