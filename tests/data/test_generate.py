import h5py
import numpy as np
import pytest
import torch

from tsgrasp.data import shards
from tsgrasp.data.dataset import DatasetConfig, GraspDataset, collate, view_ranges, view_spacings
from tsgrasp.data.generate import generate, shard_path, write_preview
from tsgrasp.data.grasps import gripper_collides
from tsgrasp.data.library import load_library
from tsgrasp.data.scenes import hits_table
from tsgrasp.geometry import PandaGripper, invert, transform_points

from ..conftest import tiny_config


def test_layout_and_meta(tiny_dataset):
    out = tiny_dataset.out
    assert (out / "meta.json").exists()
    # objects of the val split, which none of its scenes uses, are not built
    from tsgrasp.data.generate import library_indices
    from tsgrasp.data.objects import procedural_id

    built = {p.stem for p in (out / "objects").glob("*.h5")}
    assert built == {procedural_id(i, tiny_dataset.library_seed) for i in library_indices(tiny_dataset)}
    assert 5 <= len(built) < 10
    assert [shard_path(out, s).exists() for s in range(2)] == [True, True]
    assert not list(out.rglob(".*.tmp*"))


def test_scene_positives_are_collision_free(tiny_dataset):
    lib = {o.object_id: o for o in load_library(tiny_dataset.out / "objects")}
    gripper = PandaGripper()
    with h5py.File(shard_path(tiny_dataset.out, 0)) as f:
        g = f["scene_000000"]
        grasps = np.asarray(g["grasps"], dtype=np.float64)
        ids = [s.decode() for s in g["object_ids"][()]]
        poses = np.asarray(g["T_world_objs"])
    assert len(grasps) > 0
    assert not hits_table(grasps, gripper, 0.02).any()
    points = np.concatenate([
        transform_points(T, lib[i].mesh.sample(3000, seed=1)) for i, T in zip(ids, poses, strict=True)
    ])
    # own-object collisions were excluded when the object was labelled; neighbours by the scene filter.
    # Sampling differs from the generator's, so allow a sub-millimetre graze by shrinking the boxes.
    assert gripper_collides(grasps, points, gripper, margin=-0.002).mean() < 0.01


def test_dataset_example(tiny_dataset):
    ds = GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=2, points_per_frame=2000))
    ex = ds[0]
    assert ex["points"].shape == (2, 2000, 3) and ex["labels"].shape == (2, 2000)
    assert ex["grasps"].shape[1:] == (4, 4) and ex["contacts"].shape[1:] == (2, 3)
    assert ex["labels"].any()
    # points of the newest frame are in its own camera frame: in front of the camera
    assert (ex["points"][-1, :, 2] > 0).all()
    # labels agree with the contacts they were made from
    pos = ex["points"][ex["labels"]]
    d = torch.cdist(pos, ex["contacts"].reshape(-1, 3)).min(1).values
    assert (d < 0.005).all()
    again = GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=2, points_per_frame=2000))[0]
    assert torch.equal(ex["points"], again["points"])
    batch = collate([ds[0], ds[1]])
    assert batch["points"].shape == (2, 2, 2000, 3) and isinstance(batch["grasps"], list)


def test_view_spacings_grow_when_frames_hold_fewer_points(tiny_dataset):
    def span(points):
        ds = GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=2, points_per_frame=points))
        return view_spacings(ds, 3)

    dense, sparse = span(2000), span(500)
    assert 0 < dense[0] <= dense[1] and sparse[0] <= sparse[1]
    assert 1.5 < sparse[0] / dense[0] < 3 and 1.5 < sparse[1] / dense[1] < 3  # a quarter of the points: ~x2


def test_view_ranges_span_the_orbit_distances(tiny_dataset):
    ds = GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=2, points_per_frame=500))
    lo, hi = view_ranges(ds, 3)
    medians = sorted(float(ds[i]["points"][-1].norm(dim=1).median()) for i in range(3))
    assert medians[0] <= lo <= hi <= medians[-1]
    d_lo, d_hi = tiny_dataset.orbit.distance_range  # the camera looks at the table centre from these distances
    assert 0.5 * d_lo < lo and hi < 1.5 * d_hi


def test_single_frame_windows(tiny_dataset):
    n2 = len(GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=2)))
    n1 = len(GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=1)))
    assert n1 == 2 * n2
    with pytest.raises(ValueError, match="fewer than frames=3"):
        GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=3))


def test_fresh_trajectories_render_new_views(tiny_dataset):
    cfg = DatasetConfig(frames=2, points_per_frame=1000, fresh_trajectories=True)
    ds = GraspDataset(tiny_dataset.out, split=None, cfg=cfg, render=tiny_dataset.render)
    a = ds[0]
    ds.set_epoch(1)
    b = ds[0]
    assert not torch.equal(a["T_world_cams"], b["T_world_cams"])
    # seeded by (seed, epoch, index), as DatasetConfig.seed and exact resumption promise
    again = GraspDataset(tiny_dataset.out, split=None, cfg=cfg, render=tiny_dataset.render)
    again.set_epoch(1)
    assert torch.equal(again[0]["points"], b["points"])


def test_deterministic_for_a_seed(tmp_path, tiny_dataset):
    cfg = tiny_config(tmp_path / "again")
    for _ in generate(cfg):
        pass
    with h5py.File(shard_path(cfg.out, 1)) as a, h5py.File(shard_path(tiny_dataset.out, 1)) as b:
        assert sorted(a) == sorted(b)
        for key in a:
            np.testing.assert_array_equal(a[key]["traj_0/depth"][()], b[key]["traj_0/depth"][()])
            np.testing.assert_array_equal(a[key]["grasps"][()], b[key]["grasps"][()])


def test_killed_worker_leaves_no_complete_shard_and_rerun_finishes(tmp_path, monkeypatch):
    cfg = tiny_config(tmp_path / "crash")
    calls = {"n": 0}
    real = shards.depth_to_uint16

    def dying(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:  # inside the first shard, after one scene was written
            raise KeyboardInterrupt("simulated kill")
        return real(*args, **kwargs)

    monkeypatch.setattr(shards, "depth_to_uint16", dying)
    with pytest.raises(KeyboardInterrupt):
        for _ in generate(cfg):
            pass
    assert not shard_path(cfg.out, 0).exists()
    # a SIGKILLed worker cannot clean up: its partial file stays under the temp name, never the final one
    stale = cfg.out / "shards" / ".shard-00000.h5.tmp99999.h5"
    stale.write_bytes(b"partial")
    monkeypatch.setattr(shards, "depth_to_uint16", real)
    events = list(generate(cfg))
    assert shard_path(cfg.out, 0).exists() and shard_path(cfg.out, 1).exists()
    assert not list((cfg.out / "shards").glob(".*.tmp*"))
    assert len(GraspDataset(cfg.out, split=None, cfg=DatasetConfig(frames=2))) == 3
    # a third run resumes: nothing is regenerated
    before = shard_path(cfg.out, 0).stat().st_mtime_ns
    events = list(generate(cfg))
    assert any(e.skipped for e in events) and shard_path(cfg.out, 0).stat().st_mtime_ns == before


def test_changed_config_refuses_to_resume(tiny_dataset):
    from dataclasses import replace

    with pytest.raises(ValueError, match="different config"):
        next(iter(generate(replace(tiny_dataset, seed=99))))


def test_preview_png(tiny_dataset):
    path = write_preview(tiny_dataset.out)
    assert path.exists() and path.stat().st_size > 10_000
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_camera_frames_consistent(tiny_dataset):
    """GT grasps in the example equal world grasps mapped by inv(T_world_latest)."""
    ds = GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=2, points_per_frame=500))
    ex = ds[0]
    with h5py.File(ds.index[0][0]) as f:
        world = np.asarray(f[ds.index[0][1]]["grasps"], dtype=np.float64)
    T = ex["T_world_latest"].double().numpy()
    np.testing.assert_allclose(invert(T) @ world, ex["grasps"].double().numpy(), atol=1e-4)


def test_sensor_augmentation_changes_depth(tiny_dataset):
    base = DatasetConfig(frames=2, points_per_frame=1500)
    from dataclasses import replace

    plain = GraspDataset(tiny_dataset.out, split=None, cfg=base)[0]
    noisy = GraspDataset(tiny_dataset.out, split=None, cfg=replace(base, sensor="underwater-stereo"))[0]
    assert plain["points"].shape == noisy["points"].shape
    assert not torch.equal(plain["points"], noisy["points"])
    with pytest.raises(ValueError, match="sensor must be"):
        DatasetConfig(sensor="lidar")


def test_generate_from_a_real_acronym_layout_tree(tmp_path):
    """A miniature ACRONYM tree (grasps/*.h5 + meshes/...) goes through the same generator."""
    import trimesh

    from tsgrasp.data.library import LibraryConfig

    root = tmp_path / "acronym"
    (root / "grasps").mkdir(parents=True)
    (root / "meshes" / "Box").mkdir(parents=True)
    trimesh.creation.box(extents=[4.0, 8.0, 10.0]).export(root / "meshes" / "Box" / "abc.obj")  # centimetres
    T = np.tile(np.eye(4), (2, 1, 1))
    T[0, :3, 3] = [0, 0, -0.1034]  # approach +z, closes across the 4 cm side
    # closes along z across the 10 cm side (approach +x): the pads start inside the box, no valid contacts
    T[1, :3, :3] = np.array([[0, 0, 1.0], [0, -1.0, 0], [1.0, 0, 0]]).T
    T[1, :3, 3] = [-0.1034, 0, 0]
    with h5py.File(root / "grasps" / "Box_abc_0.01.h5", "w") as f:
        f["object/file"] = np.bytes_("meshes/Box/abc.obj")
        f["object/scale"] = 0.01
        f["grasps/transforms"] = T
        f["grasps/qualities/flex/object_in_gripper"] = np.array([1, 1])
    cfg = tiny_config(tmp_path / "out", scenes=1, library=LibraryConfig(acronym_dir=root), object_split=False,
                      split_fractions=(1.0, 0.0, 0.0))
    for _ in generate(cfg):
        pass
    lib = load_library(cfg.out / "objects")
    assert [o.object_id for o in lib] == ["Box_abc_0.01"] and lib[0].family == "Box"  # the ACRONYM category
    assert np.allclose(lib[0].mesh.extents, [0.04, 0.08, 0.1])
    assert lib[0].grasps.positives.transforms.shape == (1, 4, 4)  # the second grasp has no valid contacts
    assert shard_path(cfg.out, 0).exists()


def copy_of(tiny_dataset, dst):
    import shutil
    from dataclasses import replace

    shutil.copytree(tiny_dataset.out, dst)
    return replace(tiny_dataset, out=dst)


def mtimes(out):
    return {p.name: p.stat().st_mtime_ns for p in (out / "shards").glob("*.h5")}


def test_resume_by_another_path_or_after_moving(tmp_path, tiny_dataset, monkeypatch):
    """meta.json stored `out`: the same data set reached as ./data or /abs/data refused to resume."""
    from dataclasses import replace

    cfg = copy_of(tiny_dataset, tmp_path / "data")
    before = mtimes(cfg.out)
    monkeypatch.chdir(tmp_path)
    events = list(generate(replace(cfg, out=type(cfg.out)("data"))))
    assert any(e.skipped for e in events) and mtimes(cfg.out) == before
    (tmp_path / "data").rename(tmp_path / "moved")
    list(generate(replace(cfg, out=tmp_path / "moved", workers=2)))
    assert mtimes(tmp_path / "moved") == before


def test_fewer_scenes_than_on_disk_is_refused(tmp_path, tiny_dataset):
    from dataclasses import replace

    cfg = copy_of(tiny_dataset, tmp_path / "data")
    with pytest.raises(ValueError, match=r"holds a data set of 3 scenes .*--scenes 3 \(or more"):
        list(generate(replace(cfg, scenes=2)))


def test_more_scenes_completes_the_short_last_shard(tmp_path, tiny_dataset):
    """3 scenes at 2 per shard leave shard 1 with one scene; --scenes 4 used to take it as complete."""
    from dataclasses import replace

    cfg = copy_of(tiny_dataset, tmp_path / "data")
    before = mtimes(cfg.out)
    list(generate(replace(cfg, scenes=4)))
    after = mtimes(cfg.out)
    assert after["shard-00000.h5"] == before["shard-00000.h5"] and after["shard-00001.h5"] != before["shard-00001.h5"]
    with h5py.File(shard_path(cfg.out, 1)) as f, h5py.File(shard_path(tiny_dataset.out, 1)) as old:
        assert sorted(f) == ["scene_000002", "scene_000003"]
        np.testing.assert_array_equal(f["scene_000002/traj_0/depth"][()], old["scene_000002/traj_0/depth"][()])
    assert len(GraspDataset(cfg.out, split=None, cfg=DatasetConfig(frames=2))) == 4
    with pytest.raises(ValueError, match="holds a data set of 4 scenes"):
        list(generate(cfg))


def test_stale_temporary_files_are_cleaned_on_resume(tmp_path, tiny_dataset):
    import os

    cfg = copy_of(tiny_dataset, tmp_path / "data")
    stale = [cfg.out / ".meta.json.tmp99999.json", cfg.out / "objects" / ".box.h5.tmp99998.h5",
             cfg.out / "shards" / ".shard-00001.h5.tmp99997.h5"]
    live = cfg.out / "shards" / f".shard-00000.h5.tmp{os.getppid()}.h5"  # a running writer's file stays
    for p in [*stale, live]:
        p.write_bytes(b"partial")
    list(generate(cfg))
    assert not any(p.exists() for p in stale) and live.exists()


def test_a_split_without_objects_is_refused_not_filled_from_other_splits(tmp_path, tiny_dataset):
    """Scenes of a split with no objects silently used every object (test objects in training scenes)."""
    import shutil
    from dataclasses import replace

    from tsgrasp.data.library import LibraryConfig

    out = tmp_path / "data"
    (out / "objects").mkdir(parents=True)
    for oid in ("bottle_3_00000", "bowl_3_00001"):  # both in the train split
        for suffix in (".h5", ".ply"):
            shutil.copy(tiny_dataset.out / "objects" / f"{oid}{suffix}", out / "objects")
    cfg = replace(tiny_dataset, out=out, scenes=2, split_fractions=(0.0, 0.0, 1.0),
                  library=replace(tiny_dataset.library, n_objects=2))
    assert isinstance(cfg.library, LibraryConfig)
    with pytest.raises(ValueError, match=r"scenes of split \['test'\] need objects of that split"):
        list(generate(cfg))
    assert not list((out / "shards").glob("*.h5"))


def test_a_set_too_small_for_its_splits_is_refused_before_any_work(tmp_path):
    """3 scenes at 0.8/0.1/0.1 made a set without val or test scenes; `tsgrasp evaluate` failed later."""
    from dataclasses import replace

    cfg = replace(tiny_config(tmp_path / "small"), split_fractions=(0.8, 0.1, 0.1))
    with pytest.raises(ValueError, match=r"3 scenes at --split-fractions 0.8 0.1 0.1 give no val scene .*"
                                         r"pass --scenes 11 \(the fewest .* --seed 3\), or make a set without it: "
                                         r"--split-fractions 0.9 0 0.1"):
        list(generate(cfg))
    assert not cfg.out.exists()  # refused before anything was written
    with pytest.raises(ValueError, match="give no val and no test scene"):
        list(generate(replace(cfg, scenes=1)))
    # the suggested fix is accepted
    from tsgrasp.data.generate import check_scene_splits

    check_scene_splits(replace(cfg, scenes=11))
    check_scene_splits(replace(cfg, split_fractions=(0.9, 0.0, 0.1)))


def test_a_set_made_before_new_fields_existed_still_resumes(tmp_path, tiny_dataset):
    """meta.json of an older version lacks the fields added since; their defaults reproduce what it did."""
    import json

    cfg = copy_of(tiny_dataset, tmp_path / "data")
    meta = json.loads((cfg.out / "meta.json").read_text())
    for key in ("distribution", "holdout_family", "wrist", "bin", "pile", "backend", "ray_address"):
        del meta["config"][key]
    del meta["config"]["library"]["seed"], meta["config"]["library"]["cache"]
    (cfg.out / "meta.json").write_text(json.dumps(meta))
    before = mtimes(cfg.out)
    events = list(generate(cfg))
    assert any(e.skipped for e in events) and mtimes(cfg.out) == before
    from dataclasses import replace

    with pytest.raises(ValueError, match=r"differs in \['distribution'\]"):
        list(generate(replace(cfg, distribution="robot")))


def test_a_set_of_an_older_generator_is_not_extended_with_different_scenes(tmp_path, tiny_dataset):
    """The same seed makes other scenes since the stable-pose change: mixing them into an old set is refused."""
    import json
    from dataclasses import replace

    cfg = copy_of(tiny_dataset, tmp_path / "data")
    meta = json.loads((cfg.out / "meta.json").read_text())
    assert meta["format"] == 2
    meta["format"] = 1
    (cfg.out / "meta.json").write_text(json.dumps(meta))
    list(generate(cfg))  # complete: opens and resumes as a no-op
    assert json.loads((cfg.out / "meta.json").read_text())["format"] == 1  # the set keeps its own format
    with pytest.raises(ValueError, match=r"made by an older generator \(format 1, now 2\).*2 missing shards"):
        list(generate(replace(cfg, scenes=6)))


def test_a_test_only_set_builds_only_its_split_objects(tmp_path):
    """A large library for many unseen test shapes used to build every object, 90 % of them never used."""
    from dataclasses import replace

    from tsgrasp.data.families import procedural_family
    from tsgrasp.data.generate import library_indices
    from tsgrasp.data.objects import make_procedural, object_split, procedural_id

    base = tiny_config(tmp_path / "d")
    lib = replace(base.library, n_objects=200)
    test_only = replace(base, scenes=5, split_fractions=(0.0, 0.0, 1.0), library=lib)
    picked = library_indices(test_only)
    splits = {object_split(procedural_id(i, test_only.library_seed), procedural_family(i)) for i in picked}
    assert splits == {"test"} and 5 < len(picked) < 40  # ~10 % of 200
    everything = replace(test_only, object_split=False)
    assert library_indices(everything) == list(range(200))
    held = replace(test_only, holdout_family=("mug",))
    assert set(picked) < set(library_indices(held))  # every mug is a test object when its family is held out
    assert all(procedural_family(i) == "mug" for i in set(library_indices(held)) - set(picked))
    # the id planned before building is the id the built object gets
    assert make_procedural(picked[0], test_only.library_seed)[0] == procedural_id(picked[0], test_only.library_seed)


def test_a_folder_of_other_files_is_refused_not_written_into(tmp_path):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "todo.txt").write_text("keep me")
    (out / ".hidden.tmp123").write_text("")  # a killed writer's temp alone would not count
    with pytest.raises(ValueError, match=r"--out .*notes: expected a new or empty directory.*holds other files "
                                         r"\(todo.txt\)"):
        list(generate(tiny_config(out)))
    assert sorted(p.name for p in out.iterdir()) == [".hidden.tmp123", "todo.txt"]


def test_meta_records_the_packages_and_a_resume_under_others_warns(tmp_path, tiny_dataset, caplog):
    import json

    from tsgrasp.versions import made_with

    cfg = copy_of(tiny_dataset, tmp_path / "data")
    meta = json.loads((cfg.out / "meta.json").read_text())
    assert meta["made_with"] == made_with() and "resumed_with" not in meta
    meta["made_with"]["numpy"] = "0.0"  # as if made under another numpy
    (cfg.out / "meta.json").write_text(json.dumps(meta))
    with caplog.at_level("WARNING", logger="tsgrasp.data.resume"):
        list(generate(cfg))
    assert f"resumed with other packages than it was started with (numpy 0.0 -> {made_with()['numpy']})" in caplog.text
    meta = json.loads((cfg.out / "meta.json").read_text())
    assert meta["made_with"]["numpy"] == "0.0" and meta["resumed_with"] == [made_with()]
    caplog.clear()
    with caplog.at_level("WARNING", logger="tsgrasp.data.resume"):
        list(generate(cfg))  # the same packages as last time: nothing to say
    assert "resumed with other packages" not in caplog.text
    assert json.loads((cfg.out / "meta.json").read_text())["resumed_with"] == [made_with()]

