import shutil

import h5py
import numpy as np
import pytest
import trimesh

from tsgrasp.data.library import LibraryConfig, import_acronym, load_library, load_library_object


def test_a_mesh_name_outside_the_library_is_refused(tmp_path, tiny_dataset):
    objects = shutil.copytree(tiny_dataset.out / "objects", tmp_path / "data" / "objects")
    victim = sorted(objects.glob("*.h5"))[0]
    shutil.copy(victim.with_suffix(".ply"), tmp_path / "outside.ply")  # readable: only the path rule refuses it
    with h5py.File(victim, "r+") as f:
        del f["object/file"]
        f["object/file"] = "../../outside.ply"
    with pytest.raises(ValueError, match=rf"{victim.name}: object/file: names '../../outside.ply', which resolves"):
        load_library_object(victim)


def test_broken_library_files_are_named(tmp_path, tiny_dataset):
    objects = shutil.copytree(tiny_dataset.out / "objects", tmp_path / "objects")
    h5 = sorted(objects.glob("*.h5"))[0]
    h5.write_bytes(h5.read_bytes()[:300])
    with pytest.raises(ValueError, match=rf"{h5.name}: expected a library object file .*truncated"):
        load_library(objects)
    other = sorted(objects.glob("*.h5"))[1]
    other.with_suffix(".ply").write_text("garbage")
    with pytest.raises(ValueError, match=rf"{other.stem}.ply: expected the PLY mesh of {other.name}"):
        load_library_object(other)


def write_acronym_file(path, mesh_file: str) -> None:
    with h5py.File(path, "w") as f:
        f["object/file"] = np.bytes_(mesh_file)
        f["object/scale"] = 1.0
        f["grasps/transforms"] = np.tile(np.eye(4), (1, 1, 1))
        f["grasps/qualities/flex/object_in_gripper"] = np.array([1])


def test_acronym_mesh_paths_stay_inside_the_tree(tmp_path, caplog):
    root = tmp_path / "acronym"
    (root / "grasps").mkdir(parents=True)
    trimesh.creation.box(extents=[0.04, 0.05, 0.06]).export(tmp_path / "outside.obj")
    write_acronym_file(root / "grasps" / "Box_x_1.h5", "../outside.obj")
    out = tmp_path / "objects"
    out.mkdir()
    with pytest.raises(ValueError, match="none of the 1 ACRONYM grasp files under .* could be imported"):
        list(import_acronym(LibraryConfig(acronym_dir=root), out))
    assert "Box_x_1.h5: object/file: names '../outside.obj', which resolves outside" in caplog.text
    assert not list(out.iterdir())


def test_unreadable_acronym_files_are_skipped_by_name_and_the_rest_imported(tmp_path, caplog):
    root = tmp_path / "acronym"
    (root / "grasps").mkdir(parents=True)
    (root / "meshes").mkdir()
    trimesh.creation.box(extents=[0.04, 0.05, 0.06]).export(root / "meshes" / "box.obj")
    write_acronym_file(root / "grasps" / "Box_a_1.h5", "meshes/box.obj")
    write_acronym_file(root / "grasps" / "Box_b_1.h5", "meshes/not-downloaded.obj")  # a partial ShapeNetSem
    (root / "grasps" / "Box_c_1.h5").write_text("truncated")
    with h5py.File(root / "grasps" / "Box_d_1.h5", "w") as f:
        f["object/file"] = np.bytes_("meshes/box.obj")  # no object/scale
    out = tmp_path / "objects"
    out.mkdir()
    assert list(import_acronym(LibraryConfig(acronym_dir=root), out)) == ["Box_a_1", None, None, None]
    assert sorted(p.name for p in out.glob("*.h5")) == ["Box_a_1.h5"]
    for name in ("not-downloaded.obj", "Box_c_1.h5: expected an ACRONYM grasp file (HDF5) but cannot open it",
                 "Box_d_1.h5: expected an ACRONYM grasp file with object/file and object/scale"):
        assert name in caplog.text
    assert "remade by re-running" not in caplog.text  # that remedy is for generated shards, not a user's files


def test_mesh_import_runs_on_workers_with_progress_and_named_logs(tmp_path, caplog):
    import logging

    from tsgrasp.data.generate import generate
    from tsgrasp.data.grasps import GraspSamplerConfig

    from ..conftest import tiny_config

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box(extents=[0.05, 0.06, 0.08]).export(meshes / "box.obj")
    trimesh.creation.cylinder(radius=0.03, height=0.1).export(meshes / "can.stl")
    trimesh.creation.box(extents=[50.0, 60.0, 80.0]).export(meshes / "crate_mm.obj")  # millimetres read as m
    lib = LibraryConfig(mesh_dir=meshes, grasps=GraspSamplerConfig(n_candidates=100))
    cfg = tiny_config(tmp_path / "out", scenes=1, object_split=False, library=lib, split_fractions=(1.0, 0.0, 0.0),
                      workers=2)
    progress = []
    with caplog.at_level(logging.WARNING):
        for p in generate(cfg):
            if p.stage != "objects":
                break
            progress.append((p.done, p.total))
    assert progress == [(1, 3), (2, 3), (3, 3)]
    assert sorted(p.stem for p in (tmp_path / "out" / "objects").glob("*.h5")) == ["box", "can"]
    # the skip happened in a worker process; its reason reaches this process's log, naming the file
    assert "crate_mm.obj" in caplog.text and "--library.mesh-unit mm" in caplog.text


def test_collect_logs_names_the_mesh_for_every_warning():
    import logging
    import warnings

    from tsgrasp.data.library import collect_logs

    with collect_logs("meshes/odd.obj") as lines:
        logging.getLogger("tsgrasp.data.grasps").warning("no antipodal pair")
        warnings.warn("invalid value encountered in divide", RuntimeWarning, stacklevel=1)
    assert (logging.WARNING, "meshes/odd.obj: no antipodal pair") in lines
    assert (logging.WARNING, "meshes/odd.obj: RuntimeWarning: invalid value encountered in divide") in lines


def test_a_box_union_is_stored_with_its_boxes_as_convex_parts(tmp_path):
    pytest.importorskip("pybullet_data")
    from tsgrasp.data.grasps import GraspSamplerConfig
    from tsgrasp.data.library import make_library_object, read_convex_parts

    cfg = LibraryConfig(n_objects=1, n_random_urdfs=1, grasps=GraspSamplerConfig(n_candidates=50))
    object_id = make_library_object(1, cfg, seed=0, out_dir=tmp_path)  # index n_objects: random_urdf 000
    parts = read_convex_parts(tmp_path / f"{object_id}.h5")
    mesh = load_library_object(tmp_path / f"{object_id}.h5").mesh
    assert object_id == "urdf_000" and parts is not None and len(parts) > 1
    np.testing.assert_allclose(np.concatenate(parts).min(0), mesh.bounds[0], atol=1e-5)
    np.testing.assert_allclose(np.concatenate(parts).max(0), mesh.bounds[1], atol=1e-5)
    procedural = make_library_object(0, cfg, seed=0, out_dir=tmp_path)
    assert read_convex_parts(tmp_path / f"{procedural}.h5") is None  # CoACD or the hull for these
