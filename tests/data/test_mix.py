"""Data-set distributions: scene types and trajectory kinds recorded per example, wrist views re-drawn fresh."""

from dataclasses import replace

import h5py
import numpy as np
import pytest
import torch

from tsgrasp.data.dataset import DatasetConfig, GraspDataset
from tsgrasp.data.generate import generate, shard_path
from tsgrasp.data.render import RenderConfig

from ..conftest import tiny_config


@pytest.fixture(scope="module")
def robot_dataset(tmp_path_factory):
    cfg = tiny_config(tmp_path_factory.mktemp("robot") / "data", scenes=6, distribution="robot", object_split=False,
                      trajectories_per_scene=2, seed=3)
    for _ in generate(cfg):
        pass
    return cfg


def test_every_example_records_its_scene_type_and_trajectory(robot_dataset):
    ds = GraspDataset(robot_dataset.out, None, DatasetConfig(frames=2, points_per_frame=500))
    kinds = {(t["scene_type"], t["trajectory"]) for t in ds.tags}
    assert {s for s, _ in kinds} == {"table", "bin", "pile"} and {t for _, t in kinds} == {"orbit", "wrist"}
    assert len(ds.tags) == len(ds) == 12
    with h5py.File(shard_path(robot_dataset.out, 0)) as f:
        for key in f:
            g = f[key]
            assert g.attrs["scene_type"] in ("table", "bin", "pile")
            assert ("bin" in g) == (g.attrs["scene_type"] == "bin")
            for t in ("traj_0", "traj_1"):
                K = g[t]["K"][()]
                wrist = g[t].attrs["trajectory"] == "wrist"
                # the wrist camera's 58 deg field of view against the paper renderer's 30 deg
                assert K[1, 1] == pytest.approx(RenderConfig(width=96, height=96, fov_y_deg=58 if wrist else 30
                                                             ).camera.fy)
                near = np.linalg.norm(g[t]["T_world_cams"][-1, :3, 3]) < 1.2
                assert near == wrist


def test_wrist_examples_are_seen_from_close_and_orbits_from_afar(robot_dataset):
    ds = GraspDataset(robot_dataset.out, None, DatasetConfig(frames=2, points_per_frame=500))
    for i, tags in enumerate(ds.tags):
        z = ds[i]["points"][-1, :, 2].median().item()
        assert (z < 1.0) == (tags["trajectory"] == "wrist"), (tags, z)


def test_fresh_trajectories_keep_the_kind_and_render_the_bin(robot_dataset):
    cfg = DatasetConfig(frames=2, points_per_frame=800, fresh_trajectories=True)
    ds = GraspDataset(robot_dataset.out, None, cfg, render=robot_dataset.render)
    stored = GraspDataset(robot_dataset.out, None, replace(cfg, fresh_trajectories=False))
    for i, tags in enumerate(ds.tags):
        fresh = ds[i]
        assert not torch.equal(fresh["T_world_cams"], stored[i]["T_world_cams"])
        d = fresh["T_world_cams"][-1, :3, 3].norm().item()
        assert (d < 1.2) == (tags["trajectory"] == "wrist")
    i = next(k for k, t in enumerate(ds.tags) if t["scene_type"] == "bin")
    rec_mesh = ds.scene_mesh_of({**ds_rec(ds, i)})
    assert rec_mesh.bounds[1, 2] >= 0.08  # the bin's walls (at least 8 cm) are part of the re-rendered scene


def ds_rec(ds, i):
    from tsgrasp.data.shards import read_trajectory

    path, scene_key, traj_key, start = ds.index[i]
    return read_trajectory(ds._file(path), scene_key, traj_key, slice(start, start + 1))


def test_random_sensor_augmentation_varies_by_example(tiny_dataset):
    base = DatasetConfig(frames=2, points_per_frame=1500)
    plain = GraspDataset(tiny_dataset.out, None, base)
    mixed = GraspDataset(tiny_dataset.out, None, replace(base, sensor="random"))
    changed = [not torch.equal(plain[i]["points"], mixed[i]["points"]) for i in range(len(plain))]
    assert any(changed)
    assert torch.equal(mixed[0]["points"], GraspDataset(tiny_dataset.out, None, replace(base, sensor="random"))[0]
                       ["points"])  # the draw is seeded per example
