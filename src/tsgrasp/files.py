"""Reading the project's own files safely: names found inside data files stay inside their directory, and
a corrupt, truncated or malformed file gives a ``ValueError`` that names it and says what was expected.

A file name read from a data file (a clip's ``cameras.json``, a checkpoint pointer, a grasp file's mesh
name, a shard's object ids) is data, not a path the user chose: a clip that says ``../../home/me/.ssh/x``
or an absolute path must not make tsgrasp read a file outside the clip. Every reader resolves such names
with :func:`resolve_inside`, which follows ``..`` and symbolic links before comparing.
"""

from __future__ import annotations

import json
from pathlib import Path


def resolve_inside(root: Path, name: str, source: Path | str) -> Path:
    """``root / name``, resolved, or ``ValueError`` when it is absolute or lands outside ``root``.

    ``source`` is the data file (or ``file:key``) the name came from, so the message says where to look.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"{source}: expected a file name relative to {root}, got {name!r}")
    if Path(name).is_absolute():
        raise ValueError(f"{source}: names the absolute path {name!r}; expected a path relative to {root}")
    base = Path(root).resolve()
    target = (base / name).resolve()
    if not target.is_relative_to(base):
        raise ValueError(f"{source}: names {name!r}, which resolves outside {base}; data files may only name "
                         "files inside their own directory")
    return target


def read_json(path: Path, expected: str) -> object:
    """Parsed JSON of ``path``; ``expected`` describes the content for the error message."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as err:
        raise ValueError(f"{path}: missing; expected {expected}") from err
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: expected {expected} as JSON, but it does not parse ({err})") from err


def read_json_object(path: Path, expected: str, required: tuple[str, ...] = ()) -> dict:
    """Like :func:`read_json`, for a JSON object that must hold the ``required`` keys."""
    data = read_json(path, expected)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected {expected} (a JSON object), got {type(data).__name__}")
    missing = [k for k in required if k not in data]
    if missing:
        raise ValueError(f"{path}: expected {expected}; missing keys {missing}")
    return data


def load_tensors(path: Path) -> dict:
    """All tensors of a safetensors file; a truncated or foreign file raises ``ValueError`` naming it."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: missing; expected a safetensors file")
    try:
        return load_file(str(path))
    except SafetensorError as err:
        raise ValueError(f"{path}: expected a complete safetensors file, could not read it ({err}); the file is "
                         "truncated or not safetensors") from err
