import logging

import numpy as np
import pytest

from tsgrasp.data.families import FAMILIES, procedural_family
from tsgrasp.data.objects import family_from_id, iter_mesh_dir, make_procedural, object_split, split_of


@pytest.mark.parametrize("index", range(len(FAMILIES)))
def test_every_family_is_graspable_size(index):
    object_id, mesh = make_procedural(index, seed=1)
    ext = np.sort(mesh.extents)
    assert ext[0] <= 0.075 + 1e-9 and 0.05 - 1e-9 <= ext[2] <= 0.22 + 1e-9
    assert np.isfinite(mesh.vertices).all()
    assert object_id.startswith(list(FAMILIES)[index] + "_") and procedural_family(index) == list(FAMILIES)[index]


def test_household_families_exist_and_earlier_objects_keep_their_family():
    assert {"box", "can", "bottle", "mug", "bowl", "tool", "blob", "plate"} <= set(FAMILIES)
    # objects 0-9 were made before can/tool/plate/blob were added: appending keeps their ids
    assert [procedural_family(i) for i in range(10)] == sorted(list(FAMILIES)[:10])
    assert procedural_family(10) == "can" and procedural_family(10 + len(FAMILIES)) == "can"


def test_families_have_their_shapes():
    rng = np.random.default_rng
    plate = FAMILIES["plate"](rng(0))
    assert np.sort(plate.extents)[0] <= 0.02 and np.sort(plate.extents)[1] >= 0.05  # thin and flat
    tool = FAMILIES["tool"](rng(0))
    assert np.max(tool.extents) >= 3 * np.sort(tool.extents)[0]  # long handle
    blob = FAMILIES["blob"](rng(3))
    assert blob.volume < 0.999 * blob.convex_hull.volume  # dented: not convex
    can = FAMILIES["can"](rng(0))
    assert can.volume < 0.999 * can.convex_hull.volume  # recessed lid inside its rim
    for name in ("can", "tool", "plate", "blob"):  # closed surfaces: volumes, contacts, convex parts
        assert all(FAMILIES[name](rng(s)).is_watertight for s in range(5)), name


def test_held_out_families_are_test_objects_only():
    ids = [f"mug_0_{i:05d}" for i in range(200)]
    assert {object_split(i, "mug", ("mug",)) for i in ids} == {"test"}
    assert [object_split(i, "box", ("mug",)) for i in ids] == [split_of(i) for i in ids]


def test_family_from_id_reads_prefixes():
    assert family_from_id("mug_0_00012") == "mug"
    assert family_from_id("Mug_10f6e09036_0.0002682") == "Mug"  # ACRONYM file names
    assert family_from_id("scan42") == "mesh" and family_from_id("017_box") == "mesh"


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
    import trimesh

    from tsgrasp.data.objects import make_random_urdf

    object_id, mesh, parts = make_random_urdf(5)
    assert object_id == "urdf_005" and mesh.is_watertight
    assert np.sort(mesh.extents)[0] <= 0.075 + 1e-9
    # its boxes, in the fitted object's frame, are a convex decomposition of it: the same bounds, each box
    # inside the mesh (its vertices on or within the surface), together at least the mesh's volume
    assert len(parts) == 4
    np.testing.assert_allclose(np.concatenate(parts).min(0), mesh.bounds[0], atol=1e-6)
    np.testing.assert_allclose(np.concatenate(parts).max(0), mesh.bounds[1], atol=1e-6)
    hulls = [trimesh.convex.convex_hull(p) for p in parts]
    for hull in hulls:  # signed distance > 0 inside the mesh
        assert (trimesh.proximity.signed_distance(mesh, hull.vertices) > -1e-4).all()
    assert sum(h.volume for h in hulls) >= mesh.volume * (1 - 1e-6)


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
