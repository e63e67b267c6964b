from pathlib import Path

import pytest

from tsgrasp.data.generate import GenerateConfig, generate
from tsgrasp.data.grasps import GraspSamplerConfig
from tsgrasp.data.library import LibraryConfig
from tsgrasp.data.render import RenderConfig


def tiny_config(out: Path, **overrides) -> GenerateConfig:
    """A data set small enough for unit tests: few objects, few candidates, small images."""
    base = dict(
        out=out, scenes=3, frames=2, trajectories_per_scene=1, scenes_per_shard=2, seed=3,
        library=LibraryConfig(n_objects=10, grasps=GraspSamplerConfig(n_candidates=300)),
        render=RenderConfig(width=96, height=96),
    )
    base.update(overrides)
    return GenerateConfig(**base)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> GenerateConfig:
    cfg = tiny_config(tmp_path_factory.mktemp("tiny") / "data")
    for _ in generate(cfg):
        pass
    return cfg
