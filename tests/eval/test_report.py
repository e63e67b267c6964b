import json

import numpy as np
import pytest
import torch

from tsgrasp.eval.consistency import ConsistencyConfig, cell_means, rmse_between
from tsgrasp.eval.evaluate import EvaluateConfig, load_methods, run_evaluation
from tsgrasp.eval.physics import PhysicsEvalConfig
from tsgrasp.eval.report import write_report
from tsgrasp.model.cgn import CGNConfig, ContactGraspNet
from tsgrasp.model.heads import HeadConfig
from tsgrasp.model.net import TSGraspConfig, TSGraspNet
from tsgrasp.model.pointnet2 import PointNet2MSGConfig
from tsgrasp.model.unet import UNetConfig


def tiny_loader(name: str) -> torch.nn.Module:
    torch.manual_seed(0)
    heads = HeadConfig(in_dim=16, hidden=16)
    if name == "contact-graspnet":
        bb = PointNet2MSGConfig(num_points=512, n_centres=(128, 32), radii=((0.02, 0.04), (0.04, 0.08)),
                                n_samples=((8, 16), (8, 16)), sa_mlps=(((8, 16), (8, 16)), ((16, 16), (16, 16))),
                                global_mlp=(32,), fp_mlps=((32,), (16,)))
        return ContactGraspNet(CGNConfig(backbone=bb, heads=heads))
    frames = 4 if name == "tsgrasp-4" else 1
    unet = UNetConfig(widths=(8,) * 8, init_dim=8, out_dim=16, stem_kernel=3, D=4 if frames > 1 else 3)
    return TSGraspNet(TSGraspConfig(frames=frames, unet=unet, heads=heads))


def test_report_builds_on_two_scenes(tmp_path, test_set):
    cfg = EvaluateConfig(data=test_set, out=tmp_path / "report", methods=("tsgrasp-4,tsgrasp-1,contact-graspnet",),
                         scenes=2, points_per_frame=1500, workspace=None, warmup=0, n_thresholds=50,
                         consistency=ConsistencyConfig(scenes=2),
                         # untrained nets: with the table check too, none of their grasps would be executed
                         physics=PhysicsEvalConfig(workers=1, fit_table=False))
    methods = load_methods(cfg.methods, tiny_loader)
    results = [r for *_, r in run_evaluation(cfg, methods)][-1]
    path = write_report(results, cfg.out)
    text = path.read_text()
    for name in ("tsgrasp-4", "tsgrasp-1", "contact-graspnet"):
        assert name in text and name in results["consistency"]
    for png in ("precision_recall.png", "success_coverage.png", "inference_time.png"):
        assert (cfg.out / png).read_bytes()[:4] == b"\x89PNG"
    metrics = json.loads((cfg.out / "metrics.json").read_text())
    assert metrics["frames"] == 2 and 0 <= metrics["coverage_upper_bound"] <= 1
    # AP intervals (paired frame bootstrap) and the number of distinct test objects they rest on
    assert results["ap_bootstrap"]["frames"] == 2 and results["test_objects"] >= 1
    # the per-frame counts behind them, saved for paired comparisons across reports (not in the JSON)
    from tsgrasp.eval.report import read_frame_counts
    saved = read_frame_counts(cfg.out)
    assert set(saved) == set(results["frame_counts"]) and "frame_counts" not in metrics
    for name, counts in results["frame_counts"].items():
        np.testing.assert_array_equal(saved[name], counts)
    assert "tsgrasp-4 / tsgrasp-1 |" in text and f"{results['test_objects']} distinct objects" in text
    # AP at one positive rate: the dense methods are scored at the test set's points, so nothing changes for
    # them; CGN at its own points, whose share of positives differs, gets its own row and rescaled AP
    ref = results["positive_rate"]
    for name in ("tsgrasp-4", "tsgrasp-1", "contact-graspnet (nn-spread)"):
        m = results["methods"][name]
        assert m["positive_rate"] == ref and abs(m["ap_matched"] - m["ap"]) < 1e-9
    cgn = results["methods"]["contact-graspnet"]
    assert ("## AP at one positive rate" in text) == (abs(cgn["positive_rate"] - ref) > 1e-3 * ref)
    boot = results["ap_bootstrap"]
    assert set(boot["matched_ap_ci95"]) == set(results["methods"])
    np.testing.assert_allclose(boot["matched_ap_ci95"]["tsgrasp-1"], boot["ap_ci95"]["tsgrasp-1"], rtol=1e-9)
    # physics columns for every method, none for the spread entry
    for name in ("tsgrasp-4", "tsgrasp-1", "contact-graspnet"):
        ph = results["methods"][name]["physics"]
        assert ph["frames"] == 2 and 0 < ph["trials"] <= 2 * 10
        assert 0 <= ph["success@1"] <= 1 and 0 <= ph["success@10"] <= 1
        assert sum(ph["outcomes"].values()) == ph["trials"]
    assert "physics" not in results["methods"]["contact-graspnet (nn-spread)"]
    assert "## Physics" in text and "## Reproduce" in text and "## Calibration" in text
    assert (cfg.out / "reliability.png").read_bytes()[:4] == b"\x89PNG"
    for m in results["methods"].values():
        assert np.asarray(m["reliability"]).shape == (10, 3)
    prov = results["provenance"]
    assert 1 <= min(prov["threads_used"]) <= max(prov["threads_used"]) <= prov["threads"]
    assert len(prov["data_sha256"]) == 64 and prov["command"].startswith("tsgrasp evaluate --data ")
    # deterministic for a seed
    again = [r for *_, r in run_evaluation(cfg, load_methods(cfg.methods, tiny_loader))][-1]
    for name in results["methods"]:
        np.testing.assert_equal(again["methods"][name]["ap"], results["methods"][name]["ap"])
        assert again["methods"][name].get("physics") == results["methods"][name].get("physics")


def test_consistency_counts_one_sided_cells_as_zero():
    a = cell_means(np.array([[0.01, 0, 0], [0.02, 0, 0], [0.5, 0, 0]]), np.array([0.2, 0.4, 1.0]), 0.03)
    b = cell_means(np.array([[0.015, 0, 0]]), np.array([0.5]), 0.03)
    r_all, r_shared, n_all, n_shared = rmse_between(a, b)
    assert (n_all, n_shared) == (2, 1)
    assert r_shared == pytest.approx(0.2)
    assert r_all == pytest.approx(np.sqrt((0.2**2 + 1.0**2) / 2))


def test_objects_dir_generates_scenes_on_the_fly(tmp_path):
    import trimesh

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box(extents=[0.05, 0.08, 0.12]).export(meshes / "box.stl")
    trimesh.creation.cylinder(radius=0.03, height=0.1).export(meshes / "can.obj")
    cfg = EvaluateConfig(data=None, objects=meshes, out=tmp_path / "report", methods=("tsgrasp-1",), scenes=1,
                         points_per_frame=1500, warmup=0, n_thresholds=20, consistency=ConsistencyConfig(enabled=False),
                         physics=PhysicsEvalConfig(enabled=False))
    results = [r for *_, r in run_evaluation(cfg, load_methods(cfg.methods, tiny_loader))][-1]
    assert results["frames"] == 1 and "tsgrasp-1" in results["methods"]
    assert (tmp_path / "report" / "scenes" / "meta.json").exists()


def test_report_prints_no_nan_and_flags_short_timings(tmp_path):
    """A test split without positives gave `AP nan`, and 2 timed frames read like a measurement."""
    from tsgrasp.eval.metrics import thresholds

    ths = thresholds(20).tolist()
    nan = float("nan")
    method = {"ap": nan, "precision": [nan] * len(ths), "recall": [nan] * len(ths), "coverage": [0.0] * len(ths),
              "time_mean_s": 0.1, "time_std_s": 0.01, "time_n": 2}
    results = {"config": {"points_per_frame": 1500, "workspace": None, "seed": 0, "warmup": 0,
                          "consistency": {"cell": 0.03}},
               "frames": 2, "scored_points": 3000, "positive_rate": 0.0, "coverage_upper_bound": nan,
               "thresholds": ths, "methods": {"tsgrasp-1": method, "tsgrasp-4": {**method, "time_n": 0}},
               "consistency": {"tsgrasp-1": {"rmse": nan, "rmse_shared": nan, "cells": 0, "shared_cells": 0}}}
    text = write_report(results, tmp_path / "r").read_text()
    assert "nan" not in text.lower()
    assert "n/a (no positive points)" in text and "n/a (no cells to compare)" in text
    assert "(only 2 timed frames: too few)" in text and "n/a (no timed frames after the warm-up)" in text
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())  # strict JSON: null, never NaN
    assert metrics["methods"]["tsgrasp-1"]["ap"] is None


def test_a_generated_test_set_draws_from_a_large_library_and_builds_only_its_test_objects(tmp_path):
    from tsgrasp.data.objects import split_of
    from tsgrasp.eval.evaluate import generate_test_set

    cfg = EvaluateConfig(data=None, out=tmp_path / "r", scenes=2, test_library_objects=60,
                         physics=PhysicsEvalConfig(workers=1))
    root = generate_test_set(cfg)
    built = sorted(p.stem for p in (root / "objects").glob("*.h5"))
    assert built and all(split_of(oid) == "test" for oid in built) and len(built) < 20
    with pytest.raises(ValueError, match="test_library_objects must be >= 1, got 0"):
        EvaluateConfig(test_library_objects=0)


def test_the_timing_sentence_names_the_threads_each_prediction_ran_with():
    from tsgrasp.eval.sections import threads_clause

    assert threads_clause({"threads": 2}) == " with 2 torch thread(s)"  # reports from before threads_used
    assert threads_clause({"threads": 2, "threads_used": [1]}) == " with 1 torch thread(s)"
    assert threads_clause({"threads": 2, "threads_used": [1, 2]}).startswith(" with 1–2 torch threads (threads=auto")
    assert threads_clause({}) == ""
    with pytest.raises(ValueError, match="threads"):
        EvaluateConfig(threads=0)


def test_a_still_window_is_evaluated_beside_the_moving_one_and_said_so(tmp_path, test_set):
    cfg = EvaluateConfig(data=test_set, out=tmp_path / "report", methods=("tsgrasp-4,tsgrasp-4@still",), scenes=2,
                         points_per_frame=1500, workspace=None, warmup=0, n_thresholds=50,
                         consistency=ConsistencyConfig(enabled=False), physics=PhysicsEvalConfig(enabled=False))
    results = [r for *_, r in run_evaluation(cfg, load_methods(cfg.methods, tiny_loader))][-1]
    moving, still = results["methods"]["tsgrasp-4"], results["methods"]["tsgrasp-4@still"]
    assert moving["ap"] != still["ap"]  # the same weights: only the older frames differ
    text = write_report(results, cfg.out).read_text()
    assert "| tsgrasp-4@still |" in text and "A name ending in @still is that model on its window's newest" in text


def test_reproduce_names_the_packages_of_the_run_and_of_the_data():
    from tsgrasp.eval.report import versions_lines

    run = {"numpy": "2.4.6", "torch": "2.13.0"}
    assert versions_lines({}) == []
    assert "The data set records none" in versions_lines({"versions": run, "data_made_with": None})[1]
    assert versions_lines({"versions": run, "data_made_with": dict(run)})[1].endswith("The same as made the data set.")
    line = versions_lines({"versions": run, "data_made_with": {"numpy": "2.3.0", "torch": "2.13.0"}})[1]
    assert line == ("Packages of this run: numpy 2.4.6, torch 2.13.0. The data set was made with: numpy 2.3.0, "
                    "torch 2.13.0.")
