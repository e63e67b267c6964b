import logging

import numpy as np
import pytest

from tsgrasp.data.objects import FAMILIES, iter_mesh_dir, make_procedural, split_of


@pytest.mark.parametrize("index", range(len(FAMILIES)))
def test_every_family_is_graspable_size(index):
    object_id, mesh = make_procedural(index, seed=1)
    ext = np.sort(mesh.extents)
    assert ext[0] <= 0.075 + 1e-9 and 0.05 - 1e-9 <= ext[2] <= 0.22 + 1e-9
    assert np.isfinite(mesh.vertices).all()
    assert object_id.startswith(sorted(FAMILIES)[index])


def test_split_is_stable_and_roughly_proportional():
    ids = [f"obj_{i}" for i in range(2000)]
    splits = [split_of(i) for i in ids]
    assert splits == [split_of(i) for i in ids]
    frac = {s: splits.count(s) / len(ids) for s in ("train", "val", "test")}
    assert abs(frac["train"] - 0.8) < 0.04 and abs(frac["test"] - 0.1) < 0.03


def test_broken_meshes_are_skipped_not_fatal(tmp_path, caplog):
    good = tmp_path / "good.obj"
    good.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    (tmp_path / "nan.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "garbage.stl").write_bytes(b"\x00\x01 not a mesh")
    with caplog.at_level(logging.WARNING):
        loaded = list(iter_mesh_dir(tmp_path))
    assert [i for i, _ in loaded] == ["good"]
    assert "nan.obj" in caplog.text and "garbage.stl" in caplog.text


def test_mesh_dir_errors_are_clear(tmp_path):
    with pytest.raises(ValueError, match="expected a directory"):
        list(iter_mesh_dir(tmp_path / "missing"))
    with pytest.raises(ValueError, match="no mesh files"):
        list(iter_mesh_dir(tmp_path))


def test_random_urdfs_are_unioned_and_scaled():
    pytest.importorskip("pybullet_data")
    from tsgrasp.data.objects import make_random_urdf

    object_id, mesh = make_random_urdf(5)
    assert object_id == "urdf_005" and mesh.is_watertight
    assert np.sort(mesh.extents)[0] <= 0.075 + 1e-9
