"""Where a report's test data came from: the content hash of a data set, its generator format, and the
commands that remake the data and rerun the evaluation, so every number in ``reports/`` can be reproduced."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from ..data.resume import RUN_ONLY, VERSION_KEYS


def command_for(cfg, defaults, prefix: str = "") -> list[str]:
    """The CLI flags that reproduce the config dataclass ``cfg``: its fields that differ from ``defaults`` (the
    same dataclass with the command's defaults; nested configs against the defaults' own), and ``data``."""
    out: list[str] = []
    for f in dataclasses.fields(cfg):
        value, default = getattr(cfg, f.name), getattr(defaults, f.name)
        flag = f"--{prefix}{f.name.replace('_', '-')}"
        if dataclasses.is_dataclass(value):
            out += command_for(value, default, f"{prefix}{f.name}.")
        elif value != default or (not prefix and f.name == "data" and value is not None):
            if isinstance(value, bool):
                out.append(flag if value else f"--{prefix}no-{f.name.replace('_', '-')}")
            elif isinstance(value, tuple):
                out += [flag, *map(str, value)]
            else:
                out += [flag, str(value)]
    return out


def generate_command(root: Path) -> str | None:
    """The ``tsgrasp generate`` command that remakes a data set, from its meta.json: every setting that differs
    from the defaults, the library's included (None when meta.json is unreadable or names a mesh directory,
    which the command cannot carry)."""
    from ..data.generate import GenerateConfig
    from ..model.pretrained import config_from_dict

    try:
        c = json.loads((Path(root) / "meta.json").read_text())["config"]
        cfg = config_from_dict(GenerateConfig, {k: v for k, v in c.items() if k not in RUN_ONLY})
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if cfg.library.mesh_dir or cfg.library.acronym_dir:
        return None
    cfg = dataclasses.replace(cfg, library=dataclasses.replace(cfg.library, cache=None))  # a cache is a shortcut
    return " ".join(["tsgrasp generate --out DIR", *command_for(cfg, defaults=GenerateConfig())])


def data_format(root: Path) -> int:
    """The generator format a data set was written with (``meta.json``; 1 before formats were recorded)."""
    try:
        return int(json.loads((Path(root) / "meta.json").read_text()).get("format", 1))
    except (OSError, ValueError):
        return 1


def hash_dataset(root: Path) -> str:
    """SHA-256 of a data set's content: its meta.json without the config fields that only say where and how it
    was made (``data.resume.RUN_ONLY``: output path, worker count, ...), as canonical JSON, then the shards
    (names and bytes) in sorted order. The same data made elsewhere or with another worker count hash the same.
    Until 2026-12-22 meta.json's bytes were hashed whole (reports before then state that definition)."""
    h = hashlib.sha256()
    root = Path(root)
    meta = root / "meta.json"
    if meta.exists():
        h.update(meta.name.encode())
        h.update(meta_content(meta))
    for path in sorted((root / "shards").glob("shard-*.h5")):
        h.update(path.name.encode())
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def meta_content(path: Path) -> bytes:
    """``meta.json`` as canonical JSON without ``config`` fields in ``RUN_ONLY`` and the package records
    (``VERSION_KEYS``; its bytes if it is not a JSON object with a ``config`` object)."""
    raw = path.read_bytes()
    try:
        meta = json.loads(raw)
    except ValueError:
        return raw
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        return raw
    meta["config"] = {k: v for k, v in meta["config"].items() if k not in RUN_ONLY}
    for key in VERSION_KEYS:  # the same bytes made under other packages hash the same
        meta.pop(key, None)
    return json.dumps(meta, sort_keys=True, separators=(",", ":")).encode()


def data_made_with(root: Path) -> dict | None:
    """The package versions ``meta.json`` says made the data set (``tsgrasp.versions``), None where it predates them."""
    try:
        meta = json.loads((Path(root) / "meta.json").read_text())
    except (OSError, ValueError):
        return None
    return meta.get("made_with") if isinstance(meta, dict) else None
