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


def box_file(path, extents):
    import trimesh

    trimesh.creation.box(extents=extents).export(path)
    return path


def test_user_meshes_keep_their_true_size_by_default(tmp_path, caplog):
    """25 of 78 scanned objects were silently rescaled (0.41x-2.85x) and a millimetre mesh 'fixed' wrongly."""
    box_file(tmp_path / "pot.obj", [0.30, 0.25, 0.12])  # bigger than the procedural range: kept as it is
    box_file(tmp_path / "tiny_cup.obj", [0.03, 0.03, 0.04])
    with caplog.at_level(logging.INFO):
        meshes = dict(iter_mesh_dir(tmp_path))
    np.testing.assert_allclose(np.sort(meshes["pot"].extents), [0.12, 0.25, 0.30])
    np.testing.assert_allclose(np.sort(meshes["tiny_cup"].extents), [0.03, 0.03, 0.04])
    np.testing.assert_allclose(meshes["pot"].bounds.mean(0), 0, atol=1e-12)  # centred, not scaled
    assert "rescaled" not in caplog.text


def test_mesh_units_and_rescale_on_request(tmp_path, caplog):
    mm = tmp_path / "mm"
    mm.mkdir()
    box_file(mm / "mug.stl", [80.0, 80.0, 100.0])  # millimetres
    meshes = dict(iter_mesh_dir(mm, unit="mm"))
    np.testing.assert_allclose(np.sort(meshes["mug"].extents), [0.08, 0.08, 0.1])
    with caplog.at_level(logging.WARNING):
        assert list(iter_mesh_dir(mm)) == []  # read as metres: a 100 m mug is refused, naming the fix
    assert "mug.stl" in caplog.text and "--library.mesh-unit mm" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.INFO):
        fitted = dict(iter_mesh_dir(mm, rescale=True))
    assert np.max(fitted["mug"].extents) <= 0.22 + 1e-9
    assert "mug.stl: rescaled by 0.0009" in caplog.text  # every rescale is logged with its factor
    with pytest.raises(ValueError, match="mesh unit must be one of"):
        list(iter_mesh_dir(mm, unit="inch"))


def test_two_files_with_one_object_id_are_refused(tmp_path):
    box_file(tmp_path / "mug.obj", [0.08, 0.08, 0.1])
    box_file(tmp_path / "mug.stl", [0.07, 0.07, 0.1])
    with pytest.raises(ValueError, match=r"several mesh files map to one object id \(mug: mug.obj, mug.stl\)"):
        list(iter_mesh_dir(tmp_path))
