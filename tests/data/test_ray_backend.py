"""``--backend ray``: the local backend's shards, byte for byte, made by Ray tasks on a local 2-CPU instance."""

import shutil
from dataclasses import replace

import pytest

from tsgrasp.data.generate import generate, shard_path

from ..conftest import tiny_config

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield
    ray.shutdown()


def shard_bytes(out):
    return {p.name: p.read_bytes() for p in sorted((out / "shards").glob("*.h5"))}


def test_ray_shards_are_byte_identical_to_local_ones(tmp_path, tiny_dataset, local_ray):
    out = tmp_path / "ray"
    shutil.copytree(tiny_dataset.out / "objects", out / "objects")  # the shards are the backends' work
    cfg = replace(tiny_dataset, out=out, backend="ray")
    events = list(generate(cfg))
    assert [e.done for e in events if e.stage == "shards"] == [1, 2]
    assert shard_bytes(out) == shard_bytes(tiny_dataset.out) and len(shard_bytes(out)) == 2
    assert not list((out / "shards").glob(".*"))  # no temporary files left


def test_ray_resumes_like_the_local_backend(tmp_path, tiny_dataset, local_ray):
    out = tmp_path / "data"
    shutil.copytree(tiny_dataset.out, out)
    shard_path(out, 1).unlink()
    kept = shard_path(out, 0).stat().st_mtime_ns
    events = list(generate(replace(tiny_dataset, out=out, backend="ray")))
    assert any(e.skipped for e in events) and shard_path(out, 0).stat().st_mtime_ns == kept
    assert shard_bytes(out) == shard_bytes(tiny_dataset.out)


def test_bins_and_piles_settle_identically_on_ray_workers(tmp_path, local_ray):
    """MuJoCo settling and embree rendering in Ray worker processes give the local backend's bytes."""
    local = tiny_config(tmp_path / "local", scenes=4, scenes_per_shard=2, distribution="robot", object_split=False)
    list(generate(local))
    out = tmp_path / "ray"
    shutil.copytree(local.out / "objects", out / "objects")
    list(generate(replace(local, out=out, backend="ray", ray_address=None)))
    assert shard_bytes(out) == shard_bytes(local.out)


def test_a_missing_ray_is_named(monkeypatch, tmp_path):
    import builtins

    from tsgrasp.data.ray_backend import import_ray

    real = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ValueError, match=r"--backend ray needs Ray: pip install 'tsgrasp\[ray\]'"):
        import_ray()
