"""Atomic file writes: write under a temporary name beside the target, then rename it over the target.

A reader never sees a half-written file under the final name. A Python-level failure removes the partial
file; a killed process leaves it under its temporary name (``.<name>.tmp<pid><suffix>``), which readers
ignore and the next run of the writer cleans up.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

log = logging.getLogger(__name__)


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


def prepare_output(path: Path, directory: bool = False) -> Path:
    """Create ``path``'s parent directories (or ``path`` itself with ``directory``) and check it can be
    written, so a long computation does not fail only when it saves its result. Raises ``ValueError``."""
    path = Path(path)
    if not directory and path.is_dir():
        raise ValueError(f"{path}: is a directory; expected a file name to write")
    folder = path if directory else path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = temp_path(folder / ".tsgrasp-write-check")
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise ValueError(f"{path}: cannot write there ({err.strerror or err}); choose another output path") from err
    return path


def check_suffix(path: Path, suffixes: tuple[str, ...], expected: str) -> Path:
    """Refuse an output name whose suffix is not one of ``suffixes`` (``""``: no suffix) before any work is done,
    so a long job neither fails at its end nor writes one format under another's name. Raises ``ValueError``."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ValueError(f"{path}: expected {expected}, "
                         f"got {'suffix ' + repr(path.suffix) if path.suffix else 'no suffix'}")
    return path


FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def check_figure_path(path: Path) -> Path:
    """A figure's name must carry an image suffix: matplotlib takes the format from it (``check_suffix``)."""
    return check_suffix(path, FIGURE_SUFFIXES, f"a figure file name ending in {', '.join(FIGURE_SUFFIXES)}")


@contextmanager
def removed_if_left_empty(directory: Path) -> Iterator[None]:
    """Around a job that writes into ``directory``: if the job fails, remove the directory where the job created
    it and left it empty, so a refused run leaves nothing that looks like output."""
    directory = Path(directory)
    existed = directory.exists()
    try:
        yield
    except BaseException:
        if not existed and directory.is_dir() and not any(directory.iterdir()):
            directory.rmdir()
        raise


TEMP_NAME = re.compile(r"^\..+\.tmp(\d+)")


def clean_stale_temps(directory: Path) -> list[Path]:
    """Remove the temporary files that killed writers left in ``directory`` (see :func:`temp_path`); files of
    a process that is still running are kept, so a concurrent writer is not disturbed. Returns what went."""
    removed = []
    for tmp in sorted(Path(directory).glob(".*.tmp*")):
        match = TEMP_NAME.match(tmp.name)
        if match is None or not tmp.is_file() or pid_alive(int(match.group(1))):
            continue
        log.info("removing %s, a partial file left by an interrupted run", tmp)
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


def pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # our own earlier attempt (pids are reused): this process is not writing it now
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # exists but not ours, or unknowable: keep the file
    return True
