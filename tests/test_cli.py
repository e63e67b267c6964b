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
    out = tmp_path / "grasps.npz"
    main(["stream", str(clip), "--out", str(out), "--model", "tsgrasp-1"])
    z = np.load(out)
    assert len(z["stamps"]) == 2 and z["poses_cam"].shape[1:] == (4, 4)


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
