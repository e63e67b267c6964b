"""Resuming ``tsgrasp generate``: which config fields may change between runs on one data set, the
``meta.json`` check that refuses to mix two data sets, and which shards are complete.

A data set is extended or completed only by a run whose config matches the one it was made with (up to
:data:`RESUME_FREE`) and whose generator makes the same scenes (:data:`FORMAT`); any other run is refused
before it writes, naming what differs.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import tsgrasp

from ..atomic import write_text_atomic
from ..files import read_json_object
from ..versions import made_with, version_changes
from .shards import open_h5

if TYPE_CHECKING:
    from .generate import GenerateConfig

log = logging.getLogger(__name__)

RUN_ONLY = ("out", "workers", "preview", "backend", "ray_address")
"""Config fields that say where and how a data set was computed, not what it holds (its content hash,
``eval.provenance.hash_dataset``, leaves them out: the shards are the same bytes with 1 or 2 workers)."""
VERSION_KEYS = ("made_with", "resumed_with")
"""meta.json's records of the packages that made a set (``tsgrasp.versions``), left out of its content hash."""
# fields that may change between runs on one data set: where it lives, how it is computed, how far it goes
RESUME_FREE = (*RUN_ONLY, "scenes")


def comparable(config: dict) -> dict[str, object]:
    """A config as flat ``a.b`` keys minus :data:`RESUME_FREE`, input directories resolved to absolute
    paths, so one data set is recognised wherever it (and the shell's working directory) lives."""
    flat: dict[str, object] = {}

    def walk(d: dict, prefix: str) -> None:
        for k, v in d.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            else:
                flat[f"{prefix}{k}"] = v
    walk({k: v for k, v in config.items() if k not in RESUME_FREE}, "")
    for key in ("library.mesh_dir", "library.acronym_dir", "library.cache"):
        if flat.get(key) not in (None, "None"):
            flat[key] = str(Path(str(flat[key])).expanduser().resolve())
    return flat


FORMAT = 2
"""Generator format: bumped when the same config and seed no longer make the same scenes (2: issue 15's stable
poses and ray casting), so a set of an older format is never extended with scenes that differ from its own."""


def check_meta(cfg: GenerateConfig) -> int:
    """Write ``meta.json`` or, when resuming, refuse a config that would mix two data sets or shrink one;
    returns the generator format the set was made with.

    A resumed run may use another path to the same directory, other workers, and more scenes (the set is
    extended); fewer scenes than ``meta.json`` records are refused, since the extra shards would stay.
    """
    meta_path = cfg.out / "meta.json"
    made_by = FORMAT
    history: dict = {"made_with": made_with()}
    if meta_path.exists():
        old = read_json_object(meta_path, "the data set record (config, seed, tsgrasp version)", ("config",))
        before, now = comparable(old["config"]), comparable(cfg.to_json())
        # a field added since the data set was made had its default's effect then (that is how fields are added)
        defaults = comparable(type(cfg)().to_json())
        diff = sorted(k for k in before.keys() | now.keys() if before.get(k, defaults.get(k)) != now.get(k))
        if diff:
            raise ValueError(f"{cfg.out} was generated with a different config (differs in {diff}); "
                             "use a new --out directory")
        recorded = int(old["config"].get("scenes", 0))
        if cfg.scenes < recorded:
            raise ValueError(f"{cfg.out} holds a data set of {recorded} scenes (meta.json); --scenes {cfg.scenes} "
                             f"would leave the other {recorded - cfg.scenes} on disk. Pass --scenes {recorded} (or "
                             "more, to extend it) to resume, or use a new --out directory")
        made_by = int(old.get("format", 1))
        history = note_version_changes(cfg.out, old)
    meta = {"config": cfg.to_json(), "seed": cfg.seed, "tsgrasp_version": tsgrasp.__version__, "format": made_by,
            **history}
    write_text_atomic(meta_path, json.dumps(meta, indent=2, sort_keys=True))
    return made_by


def note_version_changes(out: Path, old: dict) -> dict:
    """The package records of a resumed set: the versions it was started with and, where this run's differ
    (a warning names them: the new shards may not match the bytes the first packages would have made), theirs."""
    if "made_with" not in old:  # made before versions were recorded
        return {"made_with": made_with()}
    history = {k: old[k] for k in VERSION_KEYS if k in old}
    now = made_with()
    changes = version_changes(history.get("resumed_with", [old["made_with"]])[-1], now)
    if changes:
        log.warning("%s: resumed with other packages than it was %s (%s); its new shards may differ in bytes from "
                    "what those would have made", out, "last resumed with" if "resumed_with" in old else "started with",
                    ", ".join(changes))
        history["resumed_with"] = [*history.get("resumed_with", []), now]
    return history


def check_format(cfg: GenerateConfig, made_by: int, todo: list[int]) -> None:
    """Refuse to add shards to a set made by an older generator: its scene ``i`` would differ from what the same
    config and seed make now (a complete set still opens and resumes as a no-op)."""
    if todo and made_by < FORMAT:
        raise ValueError(f"{cfg.out} was made by an older generator (format {made_by}, now {FORMAT}) that placed "
                         f"and rendered scenes differently; its {len(todo)} missing shards would not match the others. "
                         "Generate the set anew in a new --out directory")


def shard_path(out: Path, shard: int) -> Path:
    return Path(out) / "shards" / f"shard-{shard:05d}.h5"


def shard_scenes(cfg: GenerateConfig, shard: int) -> range:
    first = shard * cfg.scenes_per_shard
    return range(first, min(first + cfg.scenes_per_shard, cfg.scenes))


def shard_done(cfg: GenerateConfig, shard: int) -> bool:
    """Whether shard ``shard`` exists and holds exactly its scenes. A shard from a run with fewer ``--scenes``
    is short and is remade (scene ``i`` is the same in every run); an unreadable one is remade too."""
    path = shard_path(cfg.out, shard)
    if not path.exists():
        return False
    try:
        with open_h5(path) as f:
            keys = set(f)
    except ValueError as err:
        log.warning("%s; remaking it", err)
        return False
    expected = {f"scene_{i:06d}" for i in shard_scenes(cfg, shard)}
    if keys != expected:
        log.info("%s holds %d of its %d scenes (from a run with fewer --scenes); completing it", path,
                 len(keys & expected), len(expected))
        return False
    return True


def check_foreign_files(out: Path) -> None:
    """Refuse to write a data set among files that are not one: shards, objects and meta.json would mix with
    them, and a later ``rm -r`` of the data set would take them along."""
    if not out.is_dir() or (out / "meta.json").exists():
        return
    ours = {"objects", "shards", "preview.png"}  # dot-files are killed writers' temps
    foreign = sorted(p.name for p in out.iterdir() if not p.name.startswith(".") and p.name not in ours)
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ValueError(f"--out {out}: expected a new or empty directory, or a data set to resume (with "
                         f"meta.json); it holds other files ({shown}); choose another --out")
