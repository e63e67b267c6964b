import json

from tsgrasp.eval.evaluate import EvaluateConfig
from tsgrasp.eval.physics import PhysicsEvalConfig
from tsgrasp.eval.provenance import command_for, generate_command, hash_dataset


def test_command_for_reproduces_non_default_fields(tmp_path):
    cfg = EvaluateConfig(data=tmp_path, scenes=7, physics=PhysicsEvalConfig(workers=1, top_k=(1, 3)))
    flags = command_for(cfg, EvaluateConfig(data=tmp_path))
    assert flags[:2] == ["--data", str(tmp_path)]
    i = flags.index("--physics.top-k")
    assert flags[i + 1 : i + 3] == ["1", "3"]
    assert flags[flags.index("--scenes") + 1] == "7" and flags[flags.index("--physics.workers") + 1] == "1"


def test_generate_command_remakes_the_library_too(tmp_path):
    """The report's "made by" command must rebuild the same data set: the library's settings were once left out,
    and the deciding set (a 3 000-object library) regenerated from its report on the default 100 objects."""
    import dataclasses

    import tyro

    from tsgrasp.data.generate import GenerateConfig
    from tsgrasp.data.library import LibraryConfig

    cfg = GenerateConfig(out=tmp_path / "set", scenes=400, trajectories_per_scene=1, seed=41, workers=2,
                         split_fractions=(0.0, 0.0, 1.0), holdout_family=("box", "torus"), distribution="robot",
                         library=LibraryConfig(n_objects=3000, cache=tmp_path / "cache"))
    (tmp_path / "meta.json").write_text(json.dumps({"format": 2, "config": cfg.to_json()}))
    command = generate_command(tmp_path)
    assert "--library.n-objects 3000" in command and "cache" not in command and "--workers" not in command
    argv = command.split()[2:]
    argv[argv.index("DIR")] = str(cfg.out)
    rebuilt = tyro.cli(GenerateConfig, args=argv)
    assert rebuilt == dataclasses.replace(cfg, workers=1, library=dataclasses.replace(cfg.library, cache=None))
    (tmp_path / "meta.json").write_text("{}")
    assert generate_command(tmp_path) is None


def test_the_data_hash_ignores_where_and_how_a_set_was_made_but_not_what_it_holds(tiny_dataset, tmp_path):
    import shutil

    src = tiny_dataset.out
    copy = tmp_path / "elsewhere"
    shutil.copytree(src / "shards", copy / "shards")
    meta = json.loads((src / "meta.json").read_text())
    meta["config"].update(out=str(copy), workers=7)  # another path and worker count: the same data
    (copy / "meta.json").write_text(json.dumps(meta))  # and other whitespace
    assert hash_dataset(copy) == hash_dataset(src)
    meta["made_with"] = {"numpy": "0.0"}  # the record of the packages: the same bytes hash the same
    meta["resumed_with"] = [{"numpy": "0.1"}]
    (copy / "meta.json").write_text(json.dumps(meta))
    assert hash_dataset(copy) == hash_dataset(src)
    meta["config"]["seed"] += 1
    (copy / "meta.json").write_text(json.dumps(meta))
    assert hash_dataset(copy) != hash_dataset(src)
    meta["config"]["seed"] -= 1
    (copy / "meta.json").write_text(json.dumps(meta))
    shard = sorted((copy / "shards").glob("shard-*.h5"))[0]
    shard.write_bytes(shard.read_bytes() + b"\0")
    assert hash_dataset(copy) != hash_dataset(src)
