"""A shared object library: several data sets link their ``objects`` to one library built once.

The object stage is the slow part of a new data set (grasp labels for every object), and it depends only on
the library settings and seed, not on scenes or views. With ``--library.cache DIR`` the library lives in
``DIR/library-<key>/``, where the key hashes every library setting and the seed; ``library.json`` there
records them. A data set's ``objects`` is a symbolic link to that directory, so every reader (data set,
evaluation, audit, physics parts cache) finds the objects where it always does. Two data sets with the same
settings share one directory; any other setting gives another key, so a library is never reused for a
config that did not make it. Objects are written atomically one by one, so runs sharing a cache at the same
time only repeat each other's work, never corrupt it.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

from ..atomic import write_text_atomic
from ..files import read_json_object

log = logging.getLogger(__name__)

FORMAT = 1
"""Bumped when the object files change meaning, so an old cached library is not taken for a new one."""


def library_record(library: dict, seed: int) -> dict:
    """What makes a library: its settings (minus where it is cached, input folders resolved) and the seed."""
    settings = {k: v for k, v in library.items() if k not in ("cache", "seed")}
    for key in ("mesh_dir", "acronym_dir"):
        if settings.get(key) not in (None, "None"):
            settings[key] = str(Path(str(settings[key])).expanduser().resolve())
    return {"library": settings, "seed": int(seed), "format": FORMAT}


def library_dir(cache: Path, record: dict) -> Path:
    """``cache/library-<key>``: the directory of the library ``record`` describes (created, record written).

    An existing directory whose ``library.json`` records something else (a hash collision, or a hand edit)
    is refused rather than reused.
    """
    text = json.dumps(record, sort_keys=True, default=str)
    path = Path(cache).expanduser() / f"library-{hashlib.sha256(text.encode()).hexdigest()[:16]}"
    path.mkdir(parents=True, exist_ok=True)
    meta = path / "library.json"
    if meta.exists():
        old = read_json_object(meta, "the record of a cached object library", ("library", "seed"))
        if json.dumps(old, sort_keys=True, default=str) != text:
            raise ValueError(f"{meta} records another library than this data set asks for; remove {path} or use "
                             "another --library.cache directory")
    else:
        write_text_atomic(meta, json.dumps(record, indent=2, sort_keys=True, default=str))
    return path


def link_objects(objects: Path, target: Path) -> None:
    """Make the data set's ``objects`` a link to the cached library ``target`` (it may exist already)."""
    target = Path(target).resolve()
    if objects.is_symlink():
        if objects.resolve() != target:
            raise ValueError(f"{objects} links to {objects.resolve()}, not to the cached library {target} this "
                             "config uses; use a new --out directory")
        return
    if objects.exists():
        raise ValueError(f"{objects} is a directory of its own, not a link to the cached library {target}; "
                         "use a new --out directory for a data set on a cached library")
    objects.symlink_to(target, target_is_directory=True)
    log.info("objects: using the cached library %s", target)
