"""Atomic file writes: write under a temporary name beside the target, then rename it over the target.

A reader never sees a half-written file under the final name. A Python-level failure removes the partial
file; a killed process leaves it under its temporary name (``.<name>.tmp<pid><suffix>``), which readers
ignore and the next run of the writer cleans up.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def temp_path(path: Path) -> Path:
    """The temporary name for ``path``; it keeps the suffix so writers that infer the format from it work."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")


@contextmanager
def atomic_path(path: Path, mode: int | None = None) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` (with permissions ``mode`` if given)."""
    tmp = temp_path(path)
    try:
        yield tmp
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
