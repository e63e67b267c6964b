import json

import numpy as np
import pytest

from tsgrasp.cli import main


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("generate", "train", "evaluate", "stream", "demo", "export", "info"):
        assert cmd in out


def test_export_then_stream_a_clip(tmp_path, tiny_dataset):
    clip = tmp_path / "clip"
    main(["export", "--data", str(tiny_dataset.out), "--out", str(clip), "--split", "train"])
    assert (clip / "cameras.json").exists()
    out = tmp_path / "new" / "sub" / "grasps.npz"  # parents are created (they used to fail after streaming)
    main(["stream", str(clip), "--out", str(out), "--model", "tsgrasp-1"])
    z = np.load(out)
    assert len(z["stamps"]) == 2 and z["poses_cam"].shape[1:] == (4, 4)


def test_stream_writes_a_bag_of_the_clip_and_its_grasps(tmp_path, tiny_dataset, capsys):
    pytest.importorskip("rosbags")
    from tsgrasp.stream import read_recording
    from tsgrasp.stream.bagout import GRASPS_TOPIC

    from .stream.test_bagout import read_topics

    clip = tmp_path / "clip"
    main(["export", "--data", str(tiny_dataset.out), "--out", str(clip), "--split", "train"])
    main(["stream", str(clip), "--out", str(tmp_path / "g.npz"), "--model", "tsgrasp-1"])
    want = np.load(tmp_path / "g.npz")
    for name, flags in (("g.bag", []), ("g-ros2", ["--ros2-bag"])):
        main(["stream", str(clip), "--out", str(tmp_path / name), "--model", "tsgrasp-1", *flags])
        poses = [msg for _, msg in read_topics(tmp_path / name)[GRASPS_TOPIC]]
        assert [len(p.poses) for p in poses] == [int(np.sum(want["frame"] == i)) for i in range(2)]
        assert len(read_recording(tmp_path / name)) == 2
    capsys.readouterr()
    for argv in (["--out", str(tmp_path / "g.bag")], ["--out", str(tmp_path / "x.npz"), "--ros2-bag"]):
        with pytest.raises(SystemExit) as exit_info:  # refused before streaming: an existing bag, a file name
            main(["stream", str(clip), "--model", "tsgrasp-1", *argv])
        assert exit_info.value.code == 2
    err = " ".join(capsys.readouterr().err.replace("│", " ").split())
    assert "exists; expected a new name for the bag" in err and "a directory name for the ROS 2 bag" in err


def test_stream_a_lone_cloud_or_depth_image(tmp_path, tiny_dataset, capsys):
    clip = tmp_path / "cloud-clip"
    main(["export", "--data", str(tiny_dataset.out), "--out", str(clip), "--split", "train", "--points"])
    lone = str(clip / "points" / "000000.ply")
    main(["stream", lone, "--out", str(tmp_path / "one.npz"), "--model", "tsgrasp-4"])
    assert "tsgrasp-1 is the model for one view" in " ".join(capsys.readouterr().out.split())
    z = np.load(tmp_path / "one.npz")
    assert z["stamps"].tolist() == [0.0] and len(z["widths"])
    T_world_cam = z["poses_world"][0] @ np.linalg.inv(z["poses_cam"][0])  # levelled on the table it saw
    T_true = np.array(json.loads((clip / "cameras.json").read_text())["frames"][0]["T_world_cam"])
    assert abs(T_world_cam[2, 3] - T_true[2, 3]) < 0.01 and np.allclose(T_world_cam[2, :3], T_true[2, :3], atol=0.01)
    main(["stream", lone, "--out", str(tmp_path / "flat.npz"), "--model", "tsgrasp-1", "--no-level"])
    z = np.load(tmp_path / "flat.npz")
    assert np.allclose(z["poses_cam"], z["poses_world"])  # its own camera frame
    depth_clip = tmp_path / "clip"
    main(["export", "--data", str(tiny_dataset.out), "--out", str(depth_clip), "--split", "train"])
    png = depth_clip / "depth" / "000000.png"
    for argv, message in (([str(png)], "a lone depth image needs its camera's intrinsics"),
                          ([str(depth_clip), "--intrinsics", "500", "500", "20", "15"], "--intrinsics: they describe"),
                          ([str(png), "--intrinsics", "-1", "500", "20", "15"], "expected positive focal lengths")):
        with pytest.raises(SystemExit) as exit_info:
            main(["stream", *argv, "--out", str(tmp_path / "x.npz"), "--model", "tsgrasp-1"])
        assert exit_info.value.code == 2
        assert message in " ".join(capsys.readouterr().err.replace("│", " ").split())
    main(["stream", str(png), "--intrinsics", "500", "500", "20", "15", "--out", str(tmp_path / "d.npz"),
          "--model", "tsgrasp-1"])
    assert np.load(tmp_path / "d.npz")["stamps"].tolist() == [0.0]


def test_stream_in_real_time_reports_what_it_pushed(tmp_path, tiny_dataset, capsys):
    clip = tmp_path / "clip"
    main(["export", "--data", str(tiny_dataset.out), "--out", str(clip), "--split", "train"])
    main(["stream", str(clip), "--out", str(tmp_path / "g.npz"), "--model", "tsgrasp-1", "--realtime", "--speed",
          "1000"])
    out = " ".join(capsys.readouterr().out.split())
    assert "real time x1000:" in out and "frames pushed" in out and "dropped" in out
    from tsgrasp.stream import read_recording

    stamps, clip_stamps = np.load(tmp_path / "g.npz")["stamps"], read_recording(clip).stamps
    # a frame is dropped only when a newer one arrives while it waits, so never the last; at x1000 the second frame
    # comes microseconds after the first, which may still be waiting for the worker to wake: then it is replaced
    assert len(stamps) in (1, 2) and stamps[-1] == clip_stamps[-1]
    main(["stream", str(clip), "--out", str(tmp_path / "p.npz"), "--model", "tsgrasp-1", "--realtime", "--in-process"])
    assert len(np.load(tmp_path / "p.npz")["stamps"]) == 2
    with pytest.raises(SystemExit):
        main(["stream", str(clip), "--out", str(tmp_path / "h.npz"), "--realtime", "--speed", "0"])


def test_export_and_stream_a_point_cloud_clip(tmp_path, tiny_dataset, capsys):
    clip = tmp_path / "cloud-clip"
    main(["export", "--data", str(tiny_dataset.out), "--out", str(clip), "--split", "train", "--points"])
    assert sorted(p.name for p in (clip / "points").iterdir()) == ["000000.ply", "000001.ply"]
    main(["stream", str(clip), "--out", str(tmp_path / "grasps.npz"), "--model", "tsgrasp-1"])
    assert len(np.load(tmp_path / "grasps.npz")["stamps"]) == 2
    with pytest.raises(SystemExit) as exit_info:
        main(["stream", str(clip), "--out", str(tmp_path / "g2.npz"), "--depth-unit", "0.001"])
    assert exit_info.value.code == 2 and "point-cloud clip" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", "--data", str(tiny_dataset.out), "--out", str(tmp_path / "c.npz"), "--points"])


def test_atomic_path_leaves_no_partial_file(tmp_path):
    from tsgrasp.atomic import atomic_path

    target = tmp_path / "out.json"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer died")
    assert not target.exists() and not list(tmp_path.iterdir())
    with atomic_path(target) as tmp:
        tmp.write_text("whole")
    assert target.read_text() == "whole"


def test_help_lists_commands_without_importing_torch():
    import subprocess
    import sys

    code = ("import sys\nfrom tsgrasp.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print('TORCH', 'torch' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "evaluate" in res.stdout and "TORCH False" in res.stdout, res.stderr[-2000:]


def test_preset_and_model_choices_are_listed(capsys):
    for argv, choices in ((["train", "--help"], ("{tsgrasp-4-cpu,", "cgn-paper}")),
                          (["stream", "--help"], ("{tsgrasp-4,tsgrasp-4-coarse,", "contact-graspnet-sparse}"))):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 0
        out = capsys.readouterr().out
        assert all(c in out for c in choices), out


def test_stream_model_names_are_the_shipped_models():
    import typing

    from tsgrasp.model.pretrained import available
    from tsgrasp.stream.run import ModelName

    assert set(typing.get_args(ModelName)) == set(available())


def test_preset_names_match_the_presets():
    import typing

    from tsgrasp.train.presets import PRESETS, PresetName

    assert set(typing.get_args(PresetName)) == set(PRESETS)


def test_user_errors_are_one_line_and_a_hint(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("not a clip")
    with pytest.raises(SystemExit) as exit_info:
        main(["stream", str(tmp_path / "notes.txt")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[0].startswith("tsgrasp stream: error: ") and "notes.txt" in err[0]
    assert "--debug" in err[1] and "Traceback" not in "".join(err)
    with pytest.raises(ValueError, match="not a zip archive"):
        main(["stream", str(tmp_path / "notes.txt"), "--debug"])


def test_outputs_are_checked_before_the_work(tmp_path, tiny_dataset, monkeypatch, capsys):
    import tsgrasp.stream.run as run

    clip = tmp_path / "clip.npz"
    main(["export", "--data", str(tiny_dataset.out), "--out", str(clip), "--split", "train"])
    monkeypatch.setattr(run, "stream_recording", lambda *a, **k: pytest.fail("streamed before checking --out"))
    (tmp_path / "taken").mkdir()
    with pytest.raises(SystemExit):
        main(["stream", str(clip), "--out", str(tmp_path / "taken"), "--model", "tsgrasp-1"])
    assert "is a directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # a suffix naming another format would get an .npz under its name
        main(["stream", str(clip), "--out", str(tmp_path / "grasps.csv"), "--model", "tsgrasp-1"])
    err = " ".join(capsys.readouterr().err.replace("│", " ").split())  # tyro wraps its message in a box
    assert ".npz (arrays), .json (per-frame lists) or .bag" in err and not (tmp_path / "grasps.csv").exists()


def test_evaluate_objects_builds_its_scenes_with_progress_and_library_options(tmp_path, monkeypatch):
    from tsgrasp import cli
    from tsgrasp.eval import evaluate

    built = []
    monkeypatch.setattr(cli, "generate_with_progress", built.append)
    monkeypatch.setattr(evaluate, "load_methods", lambda names, **kwargs: [])

    def stop(cfg, methods):
        raise ValueError("evaluation reached")

    monkeypatch.setattr(evaluate, "run_evaluation", stop)
    with pytest.raises(SystemExit):
        main(["evaluate", "--objects", str(tmp_path / "meshes"), "--library.mesh-unit", "mm", "--library.rescale",
              "--out", str(tmp_path / "report"), "--scenes", "3"])
    (gen,) = built
    assert gen.library.mesh_dir == tmp_path / "meshes" and gen.library.mesh_unit == "mm" and gen.library.rescale
    assert gen.scenes == 3 and gen.out == tmp_path / "report" / "scenes"


def test_demo_writes_its_figure(tmp_path, capsys):
    """The README's first command."""
    out = tmp_path / "figs" / "demo.png"
    main(["demo", "--out", str(out), "--model", "tsgrasp-1", "--scene.n-objects", "3", "--scene.frames", "2",
          "--save-recording", str(tmp_path / "demo.npz")])
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "2 frames" in text and "figure written to" in text
    from tsgrasp.stream import read_recording

    assert len(read_recording(tmp_path / "demo.npz")) == 2


def test_package_is_typed():
    from importlib.resources import files

    assert files("tsgrasp").joinpath("py.typed").is_file()


def test_a_refused_evaluate_leaves_no_report_directory(tmp_path, capsys):
    out = tmp_path / "report"
    with pytest.raises(SystemExit):
        main(["evaluate", "--data", str(tmp_path / "nope"), "--out", str(out), "--methods", "no-such-model"])
    assert not out.exists() and "error" in capsys.readouterr().err
    out.mkdir()  # a directory the user made is theirs: kept
    with pytest.raises(SystemExit):
        main(["evaluate", "--data", str(tmp_path / "nope"), "--out", str(out), "--methods", "no-such-model"])
    assert out.is_dir()


def test_demo_checks_the_rerun_extra_and_the_clip_target_before_building_the_scene(tmp_path, monkeypatch, capsys):
    import importlib.util

    import tsgrasp.stream.run as run

    monkeypatch.setattr(run, "demo_recording", lambda *a, **k: pytest.fail("built the scene before checking"))
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rerun" else find_spec(name, *a))
    with pytest.raises(SystemExit) as exit_info:
        main(["demo", "--viz", "rerun", "--out", str(tmp_path / "demo.png")])
    assert exit_info.value.code == 2 and "tsgrasp[viz]" in capsys.readouterr().err
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("x")
    with pytest.raises(SystemExit):
        main(["demo", "--out", str(tmp_path / "demo.png"), "--save-recording", str(tmp_path / "mine")])
    assert "not a clip" in capsys.readouterr().err


def test_demo_refuses_a_figure_name_without_an_image_suffix_before_building_the_scene(tmp_path, monkeypatch, capsys):
    import tsgrasp.stream.run as run

    monkeypatch.setattr(run, "demo_recording", lambda *a, **k: pytest.fail("built the scene before checking"))
    for name, told in (("out", "no suffix"), ("out.tmp1", "suffix '.tmp1'")):
        with pytest.raises(SystemExit):
            main(["demo", "--out", str(tmp_path / name)])
        err = capsys.readouterr().err
        assert ".png" in err and told in err
    assert not list(tmp_path.iterdir())


def test_info_names_installed_versions_and_missing_modules():
    import numpy

    from tsgrasp.versions import installed_version

    assert installed_version("numpy", "numpy") == numpy.__version__
    assert installed_version("tsgrasp_no_such_module", "tsgrasp-no-such-dist") == "missing"


def test_info_says_whether_this_cpu_multiplies_bf16_natively(capsys):
    main(["info"])
    out = " ".join(capsys.readouterr().out.split())
    assert "bf16" in out and ("native" in out or "emulated" in out)


def test_info_lists_every_shipped_model(capsys):
    from tsgrasp.model.pretrained import available

    main(["info"])
    out = capsys.readouterr().out
    assert all(f" {name} " in out for name in available()) and "4-D U-Net" in out


def test_stream_a_float_depth_clip_and_refuse_a_unit_for_it(tmp_path, tiny_dataset, capsys):
    from tests.stream.test_recording import write_float_clip
    from tsgrasp.stream import read_recording

    main(["export", "--data", str(tiny_dataset.out), "--out", str(tmp_path / "clip"), "--split", "train"])
    clip = write_float_clip(tmp_path, read_recording(tmp_path / "clip"), ".tiff")
    main(["stream", str(clip), "--out", str(tmp_path / "g.npz"), "--model", "tsgrasp-1"])
    assert len(np.load(tmp_path / "g.npz")["stamps"]) == 2
    with pytest.raises(SystemExit) as exit_info:
        main(["stream", str(clip), "--out", str(tmp_path / "g2.npz"), "--depth-unit", "0.001"])
    assert exit_info.value.code == 2 and "holds float depth, read as metres" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # the grasps streamed just now, passed back in by mistake
        main(["stream", str(tmp_path / "g.npz"), "--out", str(tmp_path / "g3.npz")])
    assert "holds grasps written by `tsgrasp stream --out`" in capsys.readouterr().err


def test_stream_draws_the_last_frame_of_a_depth_or_a_point_clip(tmp_path, tiny_dataset, capsys):
    for kind in ("depth", "points"):
        clip = tmp_path / f"{kind}-clip"
        main(["export", "--data", str(tiny_dataset.out), "--out", str(clip), "--split", "train",
              *(["--points"] if kind == "points" else [])])
        figure = tmp_path / "figs" / f"{kind}.png"
        main(["stream", str(clip), "--out", str(tmp_path / f"{kind}.npz"), "--model", "tsgrasp-1", "--figure",
              str(figure)])
        assert figure.read_bytes()[:4] == b"\x89PNG" and f"figure of the last frame written to {figure}" in " ".join(
            capsys.readouterr().out.split())
    with pytest.raises(SystemExit):  # refused before streaming
        main(["stream", str(clip), "--out", str(tmp_path / "x.npz"), "--figure", str(tmp_path / "fig")])
    assert "expected a figure file name ending in .png" in " ".join(capsys.readouterr().err.replace("│", " ").split())
    assert not (tmp_path / "x.npz").exists()


def test_stream_a_ros_bag_gives_the_clips_grasps(tmp_path, tiny_dataset, capsys):
    pytest.importorskip("rosbags")
    from tests.stream.test_rosbag import write_bag
    from tsgrasp.stream import Recording, read_recording, write_recording

    main(["export", "--data", str(tiny_dataset.out), "--out", str(tmp_path / "export.npz"), "--split", "train"])
    rec = read_recording(tmp_path / "export.npz")  # 0.1 mm counts; a ROS driver publishes millimetres
    mm = np.round(rec.depth * (rec.depth_unit / 1e-3)).astype(np.uint16)
    rec = Recording(mm, rec.K, rec.T_world_cams, rec.stamps, 1e-3)
    write_recording(rec, tmp_path / "clip.npz")
    bag = write_bag(tmp_path / "bag", rec)
    main(["stream", str(tmp_path / "clip.npz"), "--out", str(tmp_path / "clip-grasps.npz"), "--model", "tsgrasp-1"])
    main(["stream", str(bag), "--out", str(tmp_path / "bag-grasps.npz"), "--model", "tsgrasp-1"])
    clip, from_bag = np.load(tmp_path / "clip-grasps.npz"), np.load(tmp_path / "bag-grasps.npz")
    np.testing.assert_allclose(from_bag["stamps"], clip["stamps"], atol=1e-6)
    assert len(from_bag["confidences"]) > 0
    np.testing.assert_allclose(from_bag["confidences"], clip["confidences"], atol=1e-5)
    np.testing.assert_allclose(from_bag["poses_cam"], clip["poses_cam"], atol=1e-5)
    with pytest.raises(SystemExit):
        main(["stream", str(bag), "--out", str(tmp_path / "x.npz"), "--bag.topic", "/tf"])
    assert "topic /tf is tf2_msgs/msg/TFMessage" in " ".join(capsys.readouterr().err.replace("│", " ").split())


def test_export_converts_a_bag_into_a_clip(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from tests.stream.test_rosbag import assert_same_clip, make_rec, write_bag
    from tsgrasp.stream import PointClip, read_recording

    rec = make_rec()
    bag = write_bag(tmp_path / "bag", rec)
    main(["export", "--data", str(bag), "--out", str(tmp_path / "clip")])
    assert_same_clip(read_recording(tmp_path / "clip"), rec)  # PNGs in millimetres, as the bag held them
    main(["export", "--data", str(bag), "--out", str(tmp_path / "points"), "--points"])
    assert isinstance(read_recording(tmp_path / "points"), PointClip)
    for args, message in ((["--data", str(tmp_path / "points"), "--out", str(tmp_path / "x")], "add --points"),
                          (["--data", str(bag), "--out", str(tmp_path / "y"), "--index", "2"], "is a recording"),
                          (["--data", str(tmp_path), "--out", str(tmp_path / "z")], "holds none of them")):
        with pytest.raises(SystemExit):
            main(["export", *args])
        assert message in " ".join(capsys.readouterr().err.replace("│", " ").split())


def test_stream_a_tum_sequence_gives_the_clips_grasps(tmp_path, tiny_dataset):
    from tests.stream.test_tum import write_tum
    from tsgrasp.stream import read_recording

    main(["export", "--data", str(tiny_dataset.out), "--out", str(tmp_path / "clip.npz"), "--split", "train"])
    rec = read_recording(tmp_path / "clip.npz")
    factor = 1 / rec.depth_unit  # the clip's own counts, so the frames are the same
    seq = write_tum(tmp_path / "seq", rec, factor=factor)
    main(["stream", str(tmp_path / "clip.npz"), "--out", str(tmp_path / "clip-grasps.npz"), "--model", "tsgrasp-1"])
    main(["stream", str(seq), "--out", str(tmp_path / "tum-grasps.npz"), "--model", "tsgrasp-1",
          "--tum.depth-factor", str(factor)])
    clip, tum = np.load(tmp_path / "clip-grasps.npz"), np.load(tmp_path / "tum-grasps.npz")
    assert len(tum["confidences"]) > 0
    np.testing.assert_allclose(tum["confidences"], clip["confidences"], atol=1e-5)
    main(["export", "--data", str(seq), "--out", str(tmp_path / "from-tum"), "--tum.depth-factor", str(factor)])
    np.testing.assert_array_equal(read_recording(tmp_path / "from-tum").depth, rec.depth)


def test_export_writes_ros_bags(tmp_path, tiny_dataset, capsys):
    pytest.importorskip("rosbags")
    from tsgrasp.stream import read_recording

    main(["export", "--data", str(tiny_dataset.out), "--out", str(tmp_path / "clip.npz"), "--split", "train"])
    rec = read_recording(tmp_path / "clip.npz")
    main(["export", "--data", str(tiny_dataset.out), "--out", str(tmp_path / "ros1.bag"), "--split", "train"])
    main(["export", "--data", str(tiny_dataset.out), "--out", str(tmp_path / "ros2"), "--split", "train",
          "--ros2-bag"])
    for bag in ("ros1.bag", "ros2"):
        back = read_recording(tmp_path / bag)
        np.testing.assert_allclose(back.depth * back.depth_unit, np.round(rec.depth * rec.depth_unit, 3), atol=1e-9)
        np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams, atol=1e-9)
    with pytest.raises(SystemExit):
        main(["export", "--data", str(tiny_dataset.out), "--out", str(tmp_path / "x.bag"), "--ros2-bag"])
    assert "a ROS 2 bag is a directory" in " ".join(capsys.readouterr().err.replace("│", " ").split())
