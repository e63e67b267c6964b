"""File names read from data files (a clip's ``cameras.json``, a checkpoint pointer, a grasp file's mesh
name, a shard's object ids) must stay inside the directory that file describes.

Such a name is data, not a path the user chose: a clip that says ``../../home/me/.ssh/id_rsa`` or an
absolute path must not make tsgrasp read (or report on) a file outside the clip. Every reader resolves
those names with :func:`resolve_inside`, which follows ``..`` and symbolic links before comparing.
"""

from __future__ import annotations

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
