"""``tsgrasp generate --backend ray``: the shard tasks of the local backend, run as Ray tasks.

Each task makes the scenes of one shard exactly as a local worker does (``generate.make_scene``, seeded by
scene index) and writes the shard file with the same writer into a temporary file on its own node; it
returns the file's bytes, and this process writes them under the shard's name atomically. So a cluster
needs no shared file system, a killed run leaves only complete shards, resumption is the local backend's
(the shards to make are chosen here), and the same seed gives byte-identical shards on either backend.

The object library is sent once: its files go into Ray's object store, and each worker process unpacks
them into a temporary directory the first time it runs a task of this data set (about 0.3 MB per object).

Without ``--ray-address`` a local Ray instance with ``--workers`` CPUs is started (and stopped after); with
one (``auto``, ``HOST:PORT`` or ``ray://HOST:10001``) the tasks go to that cluster. A process that has
already called ``ray.init`` (a notebook, a test) keeps its instance.
"""

from __future__ import annotations

import atexit
import logging
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import atomic_path

if TYPE_CHECKING:
    from .generate import GenerateConfig

log = logging.getLogger(__name__)

_WORKER: dict[str, str] = {}  # per Ray worker process: the key of the library it has unpacked


def import_ray():
    try:
        import ray
    except ImportError as err:
        raise ValueError("--backend ray needs Ray: pip install 'tsgrasp[ray]' (or pip install ray)") from err
    return ray


def library_files(objects_dir: Path) -> dict[str, bytes]:
    """The library's object files (grasps and meshes; not the physics parts cache) by name."""
    paths = sorted(p for p in Path(objects_dir).iterdir() if p.suffix in (".h5", ".ply") and not p.name.startswith("."))
    return {p.name: p.read_bytes() for p in paths}


def unpack_library(files_ref: list, key: str, holdout: tuple[str, ...]) -> None:
    """Make this worker's scene library the one ``key`` names (unpacked once per worker process)."""
    if _WORKER.get("key") == key:
        return
    import ray

    from .generate import _init_worker

    root = Path(tempfile.mkdtemp(prefix="tsgrasp-library-"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    for name, data in ray.get(files_ref[0]).items():
        (root / name).write_bytes(data)
    _init_worker(str(root), holdout)
    if "dir" in _WORKER:
        shutil.rmtree(_WORKER["dir"], ignore_errors=True)
    _WORKER.update(key=key, dir=str(root))


def shard_bytes(cfg: GenerateConfig, shard: int, files_ref: list, key: str) -> tuple[int, bytes, dict[str, float]]:
    """One shard's file as bytes, made on a Ray worker (``files_ref`` is nested in a list so Ray passes the
    reference instead of fetching the library for every task)."""
    import time

    from .generate import make_scene, shard_scenes
    from .shards import write_shard

    unpack_library(files_ref, key, cfg.holdout_family)
    timings: dict[str, float] = {}
    records = [make_scene(cfg, i, timings) for i in shard_scenes(cfg, shard)]
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="tsgrasp-shard-") as tmp:
        path = Path(tmp) / f"shard-{shard:05d}.h5"
        write_shard(path, records)
        data = path.read_bytes()
    timings["write"] = time.perf_counter() - t
    return shard, data, timings


def run_shards(cfg: GenerateConfig, todo: list[int]) -> Iterator[tuple[int, dict[str, float]]]:
    """Make shards ``todo`` as Ray tasks; yields ``(shard, timings)`` as each shard lands on disk."""
    from .generate import shard_path

    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        if cfg.ray_address is None:
            ray.init(num_cpus=cfg.workers, include_dashboard=False, logging_level=logging.WARNING)
        else:
            ray.init(address=cfg.ray_address, logging_level=logging.WARNING)
    pending: list = []
    try:
        if not todo:
            return
        files = ray.put(library_files(cfg.out / "objects"))
        task = ray.remote(num_cpus=1)(shard_bytes)
        pending = [task.remote(cfg, s, [files], files.hex()) for s in todo]
        log.info("ray: %d shard tasks on %s CPUs", len(pending), ray.cluster_resources().get("CPU", "?"))
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            shard, data, timings = ray.get(done[0])
            with atomic_path(shard_path(cfg.out, shard)) as tmp:
                tmp.write_bytes(data)
            yield shard, timings
    finally:
        for ref in pending:  # stopped early (an error, an interrupt): leave no tasks behind on a cluster
            ray.cancel(ref)
        if started:
            ray.shutdown()
