import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, settings

from tsgrasp.data.generate import GenerateConfig, generate
from tsgrasp.data.grasps import GraspSamplerConfig
from tsgrasp.data.library import LibraryConfig
from tsgrasp.data.render import RenderConfig
from tsgrasp.precision import workload_measures_faster as real_workload_timing  # kept before the stub below

settings.register_profile(
    "ci", derandomize=True, deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", deadline=None, max_examples=40)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))




@pytest.fixture(autouse=True)
def fp32_when_auto(monkeypatch):
    """``precision="auto"`` resolves to fp32 in tests whatever the machine measures (tests that exercise the
    choice itself override the cached probe or the workload timing), so results compare exactly with fp32
    references."""
    import tsgrasp.precision

    monkeypatch.setattr(tsgrasp.precision, "_faster", {"cpu": False, "cuda": False})
    monkeypatch.setattr(tsgrasp.precision, "workload_measures_faster", lambda device, workload: False)


@pytest.fixture
def timed_auto(monkeypatch):
    """``precision="auto"`` as on a CPU with native bf16, timing each caller's workload for real (no cache)."""
    import tsgrasp.precision

    monkeypatch.setattr(tsgrasp.precision, "workload_measures_faster", real_workload_timing)
    monkeypatch.setattr(tsgrasp.precision, "_faster", {})
    monkeypatch.setattr(tsgrasp.precision, "native_bf16", lambda device: True)
    return tsgrasp.precision


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def tiny_config(out: Path, **overrides) -> GenerateConfig:
    """A data set small enough for unit tests: few objects, few candidates, small images."""
    base = dict(
        out=out, scenes=3, frames=2, trajectories_per_scene=1, scenes_per_shard=2, seed=3,
        split_fractions=(0.8, 0.0, 0.2),  # 3 scenes have no val scene; generation refuses a split left empty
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


@pytest.fixture(scope="session")
def load_script():
    """``load_script(name)``: the module ``scripts/<name>.py`` (scripts/ is not a package)."""

    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
