"""Object families recorded per object, held-out families, and a library cache shared by data sets."""

from dataclasses import replace

import h5py
import pytest

from tsgrasp.data.generate import generate
from tsgrasp.data.grasps import GraspSamplerConfig
from tsgrasp.data.library import LibraryConfig, library_families, load_library

from ..conftest import tiny_config


def run(cfg):
    return list(generate(cfg))


def test_every_object_records_its_family(tiny_dataset):
    objects = tiny_dataset.out / "objects"
    with h5py.File(objects / "mug_3_00007.h5") as f:
        assert f["object/family"][()].decode() == "mug"
    families = library_families(objects)
    assert len(families) == len(list(objects.glob("*.h5"))) and families["bracket_3_00003"] == "bracket"
    assert {o.object_id: o.family for o in load_library(objects)} == families


def test_a_held_out_family_is_only_in_test_scenes(tmp_path, tiny_dataset):
    import shutil

    out = tmp_path / "data"
    shutil.copytree(tiny_dataset.out / "objects", out / "objects")  # same library, new scenes
    cfg = replace(tiny_dataset, out=out, scenes=6, holdout_family=("bottle", "bowl"))
    run(cfg)
    test_ids = {o.object_id for o in load_library(out / "objects", "test")}
    assert {"bottle_3_00000", "bowl_3_00001"} <= test_ids  # hashed to train without the hold-out
    assert not {"bottle_3_00000", "bowl_3_00001"} & {o.object_id for o in load_library(out / "objects", "train")}
    seen = {"train": set(), "test": set(), "val": set()}
    for path in sorted((out / "shards").glob("*.h5")):
        with h5py.File(path) as f:
            for key in f:
                seen[f[key].attrs["split"]] |= {s.decode() for s in f[key]["object_ids"][()]}
    assert seen["train"] and not {i.split("_")[0] for i in seen["train"] | seen["val"]} & {"bottle", "bowl"}


def test_holdout_names_must_exist_and_need_the_object_split(tmp_path, tiny_dataset):
    import shutil

    out = tmp_path / "data"
    shutil.copytree(tiny_dataset.out / "objects", out / "objects")
    with pytest.raises(ValueError, match=r"--holdout-family teapot: no library object is of that family; the "
                                         r"library has bottle, bowl, box"):
        run(replace(tiny_dataset, out=out, holdout_family=("teapot",)))
    with pytest.raises(ValueError, match="needs the object split"):
        replace(tiny_dataset, holdout_family=("mug",), object_split=False)
    # a training-only set holding a family out never builds that family's (test) objects, and is accepted
    from tsgrasp.data.generate import check_splits

    train_only = tmp_path / "train-only"
    (train_only / "objects").mkdir(parents=True)
    for oid in ("bottle_3_00000", "bowl_3_00001"):
        shutil.copy(tiny_dataset.out / "objects" / f"{oid}.h5", train_only / "objects")
    check_splits(replace(tiny_dataset, out=train_only, holdout_family=("mug",), split_fractions=(1.0, 0.0, 0.0)))


def test_data_sets_share_a_cached_library(tmp_path):
    lib = LibraryConfig(n_objects=4, seed=11, cache=tmp_path / "cache", grasps=GraspSamplerConfig(n_candidates=100))
    a = tiny_config(tmp_path / "a", scenes=1, seed=1, library=lib, object_split=False, split_fractions=(1.0, 0.0, 0.0))
    run(a)
    made = {p.name: p.stat().st_mtime_ns for p in (a.out / "objects").glob("*.h5")}
    assert len(made) == 4 and (a.out / "objects").is_symlink()
    b = replace(a, out=tmp_path / "b", seed=2)  # other scenes, same library
    run(b)
    assert (b.out / "objects").resolve() == (a.out / "objects").resolve()
    assert {p.name: p.stat().st_mtime_ns for p in (b.out / "objects").glob("*.h5")} == made  # nothing rebuilt
    other = replace(a, out=tmp_path / "c", library=replace(lib, n_objects=3))
    run(other)
    assert (other.out / "objects").resolve() != (a.out / "objects").resolve()
    assert len(list((other.out / "objects").glob("*.h5"))) == 3
    assert len(list((tmp_path / "cache").iterdir())) == 2


def test_a_cache_directory_recording_another_library_is_refused(tmp_path):
    import json

    lib = LibraryConfig(n_objects=2, cache=tmp_path / "cache", grasps=GraspSamplerConfig(n_candidates=50))
    cfg = tiny_config(tmp_path / "a", scenes=1, library=lib, object_split=False, split_fractions=(1.0, 0.0, 0.0))
    run(cfg)
    record = (cfg.out / "objects").resolve() / "library.json"
    edited = json.loads(record.read_text())
    edited["seed"] = 99
    record.write_text(json.dumps(edited))
    with pytest.raises(ValueError, match="records another library than this data set asks for"):
        run(replace(cfg, out=tmp_path / "b"))
