import pytest

from tsgrasp.data.generate import generate

from ..conftest import tiny_config


@pytest.fixture(scope="session")
def test_set(tmp_path_factory):
    """A two-scene test-only data set, made once for every evaluation test that reads it (none writes to it)."""
    cfg = tiny_config(tmp_path_factory.mktemp("eval") / "data", scenes=2, frames=4, split_fractions=(0, 0, 1.0))
    for _ in generate(cfg):
        pass
    return cfg.out
