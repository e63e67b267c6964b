"""The demo figure's choice of points around the drawn grasps; the demo's rerun recording."""

import sys
import types

import numpy as np
import pytest

from tsgrasp.stream.detector import Grasps
from tsgrasp.viz import around_grasps, rerun_frame_logger


def test_every_drawn_grasp_keeps_the_points_around_it_and_far_points_go():
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0, 0.1], [0.02, 0.01, 0.1], [-0.5, 0.4, 0.05]])  # one grasp far from the others
    points = rng.uniform(-2, 2, (20000, 3))
    near = around_grasps(points, centres, margin=0.1)
    for c in centres:  # the points within the margin of each grasp are all kept
        close = np.abs(points[:, :2] - c[:2]).max(1) < 0.1
        assert close.any() and near[close].all()
    assert not near[np.abs(points[:, :2]).max(1) > 0.7].any()


def fake_rerun(calls: list) -> types.ModuleType:
    """A stand-in for ``rerun`` recording each call as (function, first argument)."""
    rr = types.ModuleType("rerun")
    for name in ("init", "save", "set_time", "log"):
        setattr(rr, name, lambda first, *a, _name=name, **k: calls.append((_name, first, a)))
    for name in ("DepthImage", "Points3D", "LineStrips3D"):
        setattr(rr, name, lambda data, *a, _name=name, **k: (_name, np.asarray(data).shape))
    return rr


def test_the_rerun_logger_records_depth_points_and_one_wireframe_per_grasp(tmp_path, monkeypatch):
    calls: list = []
    monkeypatch.setitem(sys.modules, "rerun", fake_rerun(calls))
    log = rerun_frame_logger(tmp_path / "demo.rrd")
    pose = np.eye(4)[None].repeat(2, 0)
    res = Grasps(pose, pose, np.full(2, 0.04), np.array([0.9, 0.6]), np.zeros((2, 3)), 0.0, 1, {},
                 all_points_cam=np.zeros((5, 3)), all_confidences=np.linspace(0, 1, 5))
    log(3, np.ones((4, 6), np.float32), res)
    assert calls[1] == ("save", str(tmp_path / "demo.rrd"), ())
    logged = {c[1]: c[2][0] for c in calls if c[0] == "log"}
    assert logged["camera/depth"] == ("DepthImage", (4, 6))
    assert logged["camera/points"] == ("Points3D", (5, 3))
    assert logged["camera/grasps"] == ("LineStrips3D", (2 * 4, 2, 3))  # 4 segments per gripper


def test_the_rerun_logger_names_the_extra_it_needs(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    with pytest.raises(ValueError, match="tsgrasp\\[viz\\]"):
        rerun_frame_logger("x.rrd")


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG"), (".pdf", b"%PDF"), (".svg", b"<?xml")])
def test_a_figure_is_written_in_the_format_its_suffix_names_and_nothing_else_is_left(tmp_path, suffix, magic):
    import matplotlib.pyplot as plt

    from tsgrasp.viz import save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    out = save_figure(fig, tmp_path / f"f{suffix}")
    assert out.read_bytes()[: len(magic)] == magic and [p.name for p in tmp_path.iterdir()] == [out.name]


def test_a_figure_name_without_an_image_suffix_is_refused(tmp_path):
    import matplotlib.pyplot as plt

    from tsgrasp.viz import save_figure

    with pytest.raises(ValueError, match="expected a figure file name ending in .png"):
        save_figure(plt.figure(), tmp_path / "figure")
    assert not list(tmp_path.iterdir())
