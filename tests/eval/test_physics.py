import json

import numpy as np
import pytest
import trimesh

from tsgrasp.eval.clutter import ClutterConfig, on_table
from tsgrasp.eval.consistency import ConsistencyConfig
from tsgrasp.eval.evaluate import EvaluateConfig, load_methods, run_evaluation
from tsgrasp.eval.metrics import calibration_counts, expected_calibration_error, labels_at, thresholds
from tsgrasp.eval.physics import paired_success_difference, success_at_k
from tsgrasp.eval.report import at_threshold, write_clutter_report
from tsgrasp.sim import TrialResult
from tsgrasp.sim.trial import OUTCOMES

from .test_report import tiny_loader

pytest.importorskip("mujoco")


def test_thresholds_hold_exactly_one_half_and_the_report_reads_it_there():
    ths = thresholds(1000)
    assert 0.5 in ths and ths[0] == 0 and ths[-1] == 1 and np.all(np.diff(ths) > 0)
    values = list(range(len(ths)))
    assert at_threshold({"thresholds": ths.tolist()}, values) == int(np.flatnonzero(ths == 0.5)[0])
    with pytest.raises(ValueError, match="threshold 0.5"):
        at_threshold({"thresholds": [0.0, 0.4999, 1.0]}, [1, 2, 3])


def test_labels_at_arbitrary_points_follow_eq_12():
    contacts = np.array([[[0, 0, 0], [0.05, 0, 0]], [[np.nan] * 3, [np.nan] * 3]])
    pts = np.array([[0.004, 0, 0], [0.006, 0, 0], [0.05, 0.0049, 0], [1, 1, 1]])
    np.testing.assert_array_equal(labels_at(pts, contacts), [True, False, True, False])
    assert labels_at(pts, np.zeros((0, 2, 3))).sum() == 0


def test_success_at_k_counts_missing_grasps_as_failures():
    ok, bad = TrialResult(True, "held", 0, 0.03), TrialResult(False, "missed", -1, 0.0)
    frames = [[ok, bad, ok], [bad], []]
    r = success_at_k(frames, (1, 3))
    assert r["success@1"] == pytest.approx(1 / 3)
    assert r["success@3"] == pytest.approx((2 / 3 + 0 + 0) / 3)
    assert r["trials"] == 4 and r["outcomes"] == {"held": 2, "missed": 2}
    assert r["per_frame"] == [[1, 0, 1], [0], []]


def test_paired_success_difference_cancels_what_the_frames_share():
    ok, bad = TrialResult(True, "held", 0, 0.03), TrialResult(False, "missed", -1, 0.0)
    rng = np.random.default_rng(0)
    hard = rng.random(400) < 0.5  # frames where both fail
    a = success_at_k([[bad] if h else [ok] for h in hard], (1,))
    b_frames = [[bad] if h or i % 10 == 0 else [ok] for i, h in enumerate(hard)]  # b also fails 1 in 10 others
    b = success_at_k(b_frames, (1,))
    d, lo, hi = paired_success_difference(a, b)
    assert d == pytest.approx(a["success@1"] - b["success@1"]) and 0 < lo <= d <= hi
    # unpaired, a difference of ~0.05 at n = 400 would have an interval of about ±0.07, straddling zero
    assert hi - lo < 0.06
    assert paired_success_difference(a, a) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="same frames"):
        paired_success_difference(a, success_at_k([[ok]], (1,)))
    with pytest.raises(ValueError, match="per_frame"):
        paired_success_difference({"success@1": 0.5}, a)


def test_on_table_drops_objects_that_fell_off():
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[1, 0, 3] = 0.7  # beyond the 1.0 m table's edge
    poses[2, 2, 3] = -0.3
    np.testing.assert_array_equal(on_table(poses, (1.0, 1.2, 0.6)), [True, False, False])


def test_clutter_protocol_runs_and_reports(tmp_path, monkeypatch):
    from tsgrasp.eval.methods import Method

    rankings = []
    real = Method.predict

    def spy(self, window, generator=None, poses=None, selection=None, T_world_cam=None):
        rankings.append(selection)
        return real(self, window, generator, poses, selection, T_world_cam)

    monkeypatch.setattr(Method, "predict", spy)
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box(extents=[0.04, 0.06, 0.1]).export(meshes / "box.stl")
    trimesh.creation.cylinder(radius=0.025, height=0.1).export(meshes / "can.obj")
    clutter = ClutterConfig(scenes=1, objects_range=(2, 3), max_attempts=3, frames=4)
    cfg = EvaluateConfig(objects=meshes, out=tmp_path / "report", methods=("tsgrasp-4", "contact-graspnet"),
                         scenes=1, points_per_frame=1500, protocol="clutter", clutter=clutter,
                         consistency=ConsistencyConfig(enabled=False))
    stages = [s for s, *_ in run_evaluation(cfg, load_methods(cfg.methods, tiny_loader))]
    results = [r for *_, r in run_evaluation(cfg, load_methods(cfg.methods, tiny_loader))][-1]
    assert "clutter" in stages and stages[-1] == "done"
    # the executed grasp is the first of the streaming selection with the default hand check
    assert rankings and all(r is not None and r.collision_check and r.threshold == 0 for r in rankings)
    for name in cfg.methods:
        r = results["clutter"][name]
        assert r["scenes"] == 1 and 1 <= r["attempts"] <= 3 and 2 <= r["objects"] <= 3
        assert r["cleared"] <= r["successes"] <= r["attempts"]
        assert 0 <= r["success_rate"] <= 1 and 0 <= r["percent_cleared"] <= 100
        # every attempt ends as one outcome, and the held ones are the successes
        assert sum(r["outcomes"].values()) == r["attempts"] and r["outcomes"].get("held", 0) == r["successes"]
        assert set(r["outcomes"]) <= {*OUTCOMES, "no_grasp"}
        trials = [t for s in r["per_scene"] for t in s["trials"]]
        assert len(trials) == r["attempts"] and [t["outcome"] for t in trials].count("held") == r["successes"]
        assert all(("conf" in t) == (t["outcome"] != "no_grasp") and t["objects"] >= 1 for t in trials)
        binned = r["by_confidence"]
        assert sum(b["attempts"] for b in binned) == sum("conf" in t for t in trials)
        assert sum(b["held"] for b in binned) == r["successes"]
    path = write_clutter_report(results, cfg.out)
    assert "| tsgrasp-4 |" in path.read_text() and "**hand check on**" in path.read_text()
    assert "failed attempts by outcome" in path.read_text() and "by the executed grasp's confidence" in path.read_text()
    assert (cfg.out / "clutter.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((cfg.out / "clutter.json").read_text())["protocol"] == "clutter"


def test_expected_calibration_error_is_zero_when_calibrated_and_the_gap_otherwise():
    rng = np.random.default_rng(0)
    conf = rng.uniform(0, 1, 200_000)
    calibrated = rng.uniform(0, 1, conf.shape) < conf
    assert expected_calibration_error(calibration_counts(conf, calibrated)) < 0.01
    overconfident = np.full(1000, 0.9), np.r_[np.ones(300, bool), np.zeros(700, bool)]
    assert expected_calibration_error(calibration_counts(*overconfident)) == pytest.approx(0.6)
    assert np.isnan(expected_calibration_error(np.zeros((10, 3))))
