from pathlib import Path

import pytest

from tsgrasp.data.generate import generate

from ..conftest import tiny_config


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    """A 4-scene data set, every scene in the train split (the trainer's and the tasks' tests)."""
    cfg = tiny_config(tmp_path_factory.mktemp("train") / "data", scenes=4, split_fractions=(1.0, 0.0, 0.0))
    for _ in generate(cfg):
        pass
    return cfg.out
