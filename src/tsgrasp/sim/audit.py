"""Label audit: does the physics judge agree with the analytic labels of a generated data set?

For a sample of library objects, some positive and some negative grasps are executed (a) with the object
alone on the table at its most likely resting pose, and (b) in the stored scenes, among their clutter.
Grasps whose open hand would be inside the table are left out of (a): they say nothing about the label,
and the scene generator drops them anyway. The report gives, per object family, the physics success of
positives (high is good: the labels teach grasps that hold) and of negatives (low is good).
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from ..data.library import load_library_object
from ..data.objects import family_from_id
from ..data.scenes import LibraryObject, SceneConfig, hits_table
from .parts import DecompositionConfig, SceneObjects
from .trial import TrialJob, TrialResult, run_jobs
from .world import SimConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AuditConfig:
    """Execute a sample of a data set's positive and negative grasp labels in MuJoCo."""

    data: Path = Path("data/synthetic")
    """Generated data set directory (its ``objects/`` and ``shards/``)."""
    out: Path | None = None
    """Write ``audit.json`` and ``audit.md`` here (default: print only)."""
    objects: int = 30
    """Library objects sampled for the alone-on-the-table audit."""
    grasps: int = 20
    """Positive and negative grasps sampled per object (and per scene object)."""
    scenes: int = 5
    """Stored scenes audited among their clutter (0: skip)."""
    seed: int = 0
    """Seed of the sampling and of the trials."""
    workers: int = 2
    """Worker processes for the trials."""
    sim: SimConfig = field(default_factory=SimConfig)
    parts: DecompositionConfig = field(default_factory=DecompositionConfig)

    def __post_init__(self) -> None:
        if self.objects < 0 or self.grasps < 1 or self.scenes < 0 or self.workers < 1:
            raise ValueError("objects and scenes must be >= 0, grasps and workers >= 1")


def family_of(object_id: str, library: dict[str, LibraryObject] | None = None) -> str:
    """An object's family: the one its library file records (``object/family``) when ``library`` holds it,
    else the one its id names (``mug_0_00012`` → ``mug``; ids without a family prefix → ``mesh``)."""
    if library is not None and object_id in library:
        return library[object_id].family
    return family_from_id(object_id)


def pick(idx: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return np.sort(rng.choice(idx, size=min(n, len(idx)), replace=False)) if len(idx) else idx


def alone_job(sim_objects: SceneObjects, obj: LibraryObject, cfg: AuditConfig, rng: np.random.Generator,
              index: int) -> tuple[TrialJob, np.ndarray] | None:
    """Object ``obj`` alone at its most likely resting pose; sampled positives then negatives."""
    T = obj.stable_poses[int(np.argmax(obj.stable_probs))]
    Tg = T @ obj.grasps.transforms
    free = ~hits_table(Tg, cfg.sim.gripper, SceneConfig().table_allowance)
    pos = pick(np.flatnonzero(free & obj.grasps.success), cfg.grasps, rng)
    neg = pick(np.flatnonzero(free & ~obj.grasps.success), cfg.grasps, rng)
    if len(pos) + len(neg) == 0:
        return None
    labels = np.r_[np.ones(len(pos), bool), np.zeros(len(neg), bool)]
    job = TrialJob(sim_objects([obj.object_id], T[None]), Tg[np.r_[pos, neg]], None, cfg.seed, index * 10_000)
    return job, labels


def stored_scenes(root: Path, n: int) -> list[dict]:
    """The first ``n`` scenes of the data set's shards (object ids, poses, positive scene grasps)."""
    out: list[dict] = []
    if n <= 0:
        return out
    for path in sorted((root / "shards").glob("shard-*.h5")):
        with h5py.File(path, "r") as f:
            for key in sorted(f):
                g = f[key]
                ids = [s.decode() if isinstance(s, bytes) else s for s in g["object_ids"][()]]
                out.append({"object_ids": ids, "T_world_objs": np.asarray(g["T_world_objs"]),
                            "grasps": np.asarray(g["grasps"], np.float64),
                            "grasp_object": np.asarray(g["grasp_object"])})
                if len(out) >= n:
                    return out
    return out


def scene_job(sim_objects: SceneObjects, scene: dict, cfg: AuditConfig,
              rng: np.random.Generator, index: int) -> tuple[TrialJob, np.ndarray, list[str]] | None:
    """A stored scene: its positive scene grasps and object negatives moved into the scene."""
    objs = [sim_objects.library_object(o) for o in scene["object_ids"]]
    sim_objs = sim_objects(scene["object_ids"], scene["T_world_objs"])
    grasps, labels, owners = [], [], []
    for i, (obj, T) in enumerate(zip(objs, scene["T_world_objs"], strict=True)):
        pos = pick(np.flatnonzero(scene["grasp_object"] == i), cfg.grasps, rng)
        Tn = T @ obj.grasps.transforms[~obj.grasps.success]
        neg = pick(np.flatnonzero(~hits_table(Tn, cfg.sim.gripper, SceneConfig().table_allowance)), cfg.grasps, rng)
        grasps += [scene["grasps"][pos], Tn[neg]]
        labels += [np.ones(len(pos), bool), np.zeros(len(neg), bool)]
        owners += [obj.object_id] * (len(pos) + len(neg))
    if not owners:
        return None
    return TrialJob(sim_objs, np.concatenate(grasps), None, cfg.seed, index * 10_000), np.concatenate(labels), owners


def tally(rows: list[tuple[str, bool, TrialResult]]) -> dict:
    """Per family: trials and physics successes of positive and negative labels, plus outcome counts."""
    fams: dict[str, dict] = {}
    for family, label, res in [*rows, *[("all", lab, r) for _, lab, r in rows]]:
        f = fams.setdefault(family, {"positive": [0, 0], "negative": [0, 0], "outcomes": Counter()})
        key = "positive" if label else "negative"
        f[key][0] += 1
        f[key][1] += int(res.success)
        f["outcomes"][f"{key}:{res.outcome}"] += 1
    return {
        fam: {
            "positives": f["positive"][0], "positive_success": f["positive"][1] / max(f["positive"][0], 1),
            "negatives": f["negative"][0], "negative_success": f["negative"][1] / max(f["negative"][0], 1),
            "outcomes": dict(sorted(f["outcomes"].items())),
        }
        for fam, f in sorted(fams.items())
    }


def run_audit(cfg: AuditConfig, progress: Callable[[str, int, int], None] | None = None) -> dict:
    """Run the audit; returns ``{"alone": per-family table, "scenes": per-family table, "config": ...}``."""
    root = Path(cfg.data)
    paths = sorted((root / "objects").glob("*.h5"))
    if not paths:
        raise ValueError(f"{root}/objects has no object grasp files (*.h5); is {root} a generated data set?")
    rng = np.random.default_rng([cfg.seed, 31])
    chosen = [paths[i] for i in pick(np.arange(len(paths)), cfg.objects, rng)]
    library = {p.stem: load_library_object(p) for p in chosen}
    sim_objects = SceneObjects(root, cfg.parts, library)  # scene objects join the shared dict as they load
    jobs, meta = [], []
    for k, (oid, obj) in enumerate(library.items()):
        made = alone_job(sim_objects, obj, cfg, rng, k)
        if made is not None:
            jobs.append(made[0])
            meta.append(("alone", made[1], [oid] * len(made[1])))
    for k, scene in enumerate(stored_scenes(root, cfg.scenes)):
        made = scene_job(sim_objects, scene, cfg, rng, 1000 + k)
        if made is not None:
            jobs.append(made[0])
            meta.append(("scenes", made[1], made[2]))
    results = run_jobs(jobs, cfg.sim, cfg.workers, (lambda d, t: progress("trials", d, t)) if progress else None)
    rows: dict[str, list] = {"alone": [], "scenes": []}
    for (where, labels, owners), res in zip(meta, results, strict=True):
        rows[where] += [(family_of(o, library), bool(lab), r) for o, lab, r in zip(owners, labels, res, strict=True)]
    return {"config": {"data": str(root), "objects": len(chosen), "grasps": cfg.grasps, "scenes": cfg.scenes,
                       "seed": cfg.seed},
            "alone": tally(rows["alone"]), "scenes": tally(rows["scenes"])}


def audit_markdown(result: dict) -> str:
    """The audit as Markdown tables (one per setting)."""
    lines = [f"# Label audit of `{result['config']['data']}`", ""]
    for where, title in (("alone", "Objects alone on the table"), ("scenes", "In their stored scenes")):
        table = result[where]
        if not table:
            continue
        lines += [f"## {title}", "", "| family | positives | physics success | negatives | physics success |",
                  "|---|---|---|---|---|"]
        for fam, r in table.items():
            lines.append(f"| {fam} | {r['positives']} | {r['positive_success']:.2f} | {r['negatives']} | "
                         f"{r['negative_success']:.2f} |")
        lines.append("")
    return "\n".join(lines)
