"""Resumable evaluation: every scored test frame and every physics trial is kept as it is made.

A 400-scene evaluation with physics runs for the best part of an hour on a CPU; killed near its end it used to
start again from the first frame. Now each frame's scores (``scoring.score_frame``: counts, times, widths, the
grasps its physics trials will execute) and each physics job's outcomes go to one small file under
``OUT/.frames/``, written atomically, and a rerun with the same settings reads them back instead of recomputing
them: the report is the one an uninterrupted run writes (the times of frames read back are those measured when
they were scored). The cache belongs to one key: the settings that change a result (not the output path, the
thread count or the physics worker count), the methods' names and weights, and the test data's hash; a
different key clears it. ``tsgrasp evaluate`` removes it once the report is written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import shutil
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..atomic import atomic_path, write_text_atomic
from ..sim.trial import TrialResult

if TYPE_CHECKING:
    from .evaluate import EvaluateConfig
    from .methods import Method

log = logging.getLogger(__name__)

CACHE_DIR = ".frames"
"""Where, inside the report directory, the frames and trials of an unfinished evaluation are kept."""
UNKEYED = ("out", "threads", "resume")
"""Settings that change how an evaluation runs, not what it finds."""


def evaluation_key(cfg: EvaluateConfig, methods: list[Method], data_sha256: str) -> str:
    """SHA-256 of everything a frame's scores depend on."""
    conf = json.loads(json.dumps(dataclasses.asdict(cfg), default=str))
    for key in UNKEYED:
        conf.pop(key, None)
    conf["physics"].pop("workers", None)  # trials are identical for any worker count (sim.iter_jobs)
    conf["weights"] = {m.name: weights_digest(m.model) for m in methods}
    conf["data_sha256"] = data_sha256
    return hashlib.sha256(json.dumps(conf, sort_keys=True).encode()).hexdigest()


def weights_digest(model) -> str:
    """SHA-256 of a model's parameters and buffers (names and bytes), whatever their dtype or device."""
    h = hashlib.sha256()
    for name, t in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def clear_cache(out: Path) -> None:
    """Remove the kept frames and trials of the evaluation reporting to ``out``."""
    shutil.rmtree(Path(out) / CACHE_DIR, ignore_errors=True)


class FrameCache:
    """The frames and trials of one evaluation key under ``root`` (``OUT/.frames``)."""

    def __init__(self, root: Path, key: str, fresh: bool = False) -> None:
        self.root = Path(root)
        key_file = self.root / "key.txt"
        if self.root.exists() and (fresh or not key_file.is_file() or key_file.read_text().strip() != key):
            if not fresh:
                log.info("%s holds frames of other settings; starting afresh", self.root)
            self.clear()
        self.root.mkdir(parents=True, exist_ok=True)
        if not key_file.is_file():
            write_text_atomic(key_file, key + "\n")

    def frame_path(self, i: int) -> Path:
        return self.root / f"frame-{i:06d}.npz"

    def trial_path(self, k: int) -> Path:
        return self.root / f"trials-{k:06d}.json"

    def load_frame(self, i: int) -> dict[str, np.ndarray] | None:
        """Frame ``i``'s record, or None if it was not scored (or its file cannot be read: it is scored again)."""
        path = self.frame_path(i)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
            log.warning("%s: unreadable (%s); scoring the frame again", path, err)
            return None

    def save_frame(self, i: int, record: dict[str, np.ndarray]) -> None:
        with atomic_path(self.frame_path(i)) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **record)  # the counts of 1 000 thresholds are mostly runs of one value

    def load_trials(self, k: int) -> list[TrialResult] | None:
        """Physics job ``k``'s results, or None if it has not run."""
        path = self.trial_path(k)
        if not path.is_file():
            return None
        try:
            return [TrialResult(**r) for r in json.loads(path.read_text())]
        except (OSError, ValueError, TypeError) as err:
            log.warning("%s: unreadable (%s); running the job again", path, err)
            return None

    def save_trials(self, k: int, results: list[TrialResult]) -> None:
        write_text_atomic(self.trial_path(k), json.dumps([dataclasses.asdict(r) for r in results]))

    def clear(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)
