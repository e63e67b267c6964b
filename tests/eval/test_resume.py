import numpy as np
import pytest

from tsgrasp.eval.consistency import ConsistencyConfig
from tsgrasp.eval.evaluate import EvaluateConfig, load_methods, run_evaluation
from tsgrasp.eval.physics import PhysicsEvalConfig
from tsgrasp.eval.resume import CACHE_DIR

from .test_report import tiny_loader

NAMES = ("tsgrasp-4,tsgrasp-1,contact-graspnet",)


def config(data, out, **kw) -> EvaluateConfig:
    kw.setdefault("methods", NAMES)
    return EvaluateConfig(data=data, out=out, scenes=2, points_per_frame=1500, workspace=None,
                          warmup=0, n_thresholds=50, consistency=ConsistencyConfig(enabled=False),
                          physics=PhysicsEvalConfig(workers=1, fit_table=False), **kw)


def counted_methods(cfg: EvaluateConfig) -> tuple[list, list]:
    """The tiny methods, and a list that grows by one for each prediction they make."""
    methods, calls = load_methods(cfg.methods, tiny_loader), []
    for m in methods:
        predict = m.predict
        m.predict = lambda *a, _p=predict, **k: (calls.append(1), _p(*a, **k))[1]  # _p: each its own predict
    return methods, calls


def run_until(cfg: EvaluateConfig, stage: str, count: int) -> None:
    """Evaluate until ``count`` items of ``stage`` were yielded, then stop, as a killed run does."""
    seen = 0
    for s, *_ in run_evaluation(cfg, load_methods(cfg.methods, tiny_loader)):
        seen += s == stage
        if seen == count:
            return
    raise AssertionError(f"the evaluation ended before {count} {stage}")


def finish(cfg: EvaluateConfig) -> tuple[dict, int]:
    methods, calls = counted_methods(cfg)
    return [r for *_, r in run_evaluation(cfg, methods)][-1], len(calls)


def assert_same_results(a: dict, b: dict) -> None:
    assert a["methods"].keys() == b["methods"].keys()
    for name, ma in a["methods"].items():
        mb = b["methods"][name]
        for key in ("ap", "ap_matched", "precision", "recall", "coverage", "ece", "width", "physics"):
            assert (ma.get(key) == mb.get(key)) or np.allclose(ma[key], mb[key], equal_nan=True), (name, key)
        np.testing.assert_array_equal(a["frame_counts"][name], b["frame_counts"][name])
    for key in ("frames", "scored_points", "positive_rate", "coverage_upper_bound", "test_objects"):
        assert a[key] == b[key]


@pytest.fixture(scope="module")
def uninterrupted(test_set, tmp_path_factory):
    results, calls = finish(config(test_set, tmp_path_factory.mktemp("whole")))
    assert calls == 2 * 3 and results["provenance"]["resumed_frames"] == 0
    return results


def test_a_run_killed_between_frames_goes_on_from_the_next_frame(test_set, tmp_path, uninterrupted):
    cfg = config(test_set, tmp_path / "report")
    run_until(cfg, "scenes", 1)
    assert sorted(p.name for p in (cfg.out / CACHE_DIR).glob("frame-*")) == ["frame-000000.npz"]
    results, calls = finish(cfg)
    assert calls == 3  # three methods on the second frame only
    assert results["provenance"]["resumed_frames"] == 1
    assert_same_results(results, uninterrupted)
    from tsgrasp.eval.report import write_report

    text = " ".join(write_report(results, cfg.out).read_text().split())
    assert "1 of the 2 frames were scored by an earlier, interrupted run with the same settings" in text


def test_a_run_killed_during_the_physics_trials_runs_only_the_rest(test_set, tmp_path, uninterrupted):
    cfg = config(test_set, tmp_path / "report")
    run_until(cfg, "physics trials", 2)
    results, calls = finish(cfg)
    assert calls == 0 and results["provenance"]["resumed_frames"] == 2
    assert results["provenance"]["resumed_trials"] == 2
    assert_same_results(results, uninterrupted)


def test_other_settings_or_no_resume_score_every_frame_again(test_set, tmp_path):
    out = tmp_path / "report"
    run_until(config(test_set, out), "scenes", 2)  # both frames kept, for seed 0
    assert finish(config(test_set, out, seed=1))[1] == 2 * 3
    assert finish(config(test_set, out, seed=1, resume=False))[1] == 2 * 3
    assert finish(config(test_set, out, seed=1))[1] == 0  # what the --no-resume run kept
    results, calls = finish(config(test_set, out, seed=1, methods=("tsgrasp-4,tsgrasp-1",)))
    assert calls == 2 * 2 and results["provenance"]["resumed_frames"] == 0


def test_an_unreadable_kept_frame_is_scored_again(test_set, tmp_path, caplog):
    cfg = config(test_set, tmp_path / "report")
    run_until(cfg, "scenes", 2)
    (cfg.out / CACHE_DIR / "frame-000001.npz").write_bytes(b"truncated")
    results, calls = finish(cfg)
    assert calls == 3 and "frame-000001.npz: unreadable" in caplog.text


def test_the_cli_removes_the_kept_frames_once_the_report_is_written(test_set, tmp_path, monkeypatch):
    from tsgrasp.cli import main
    from tsgrasp.eval import evaluate

    monkeypatch.setattr(evaluate, "load_methods", lambda names, **kw: load_methods(names, tiny_loader))
    out = tmp_path / "report"
    main(["evaluate", "--data", str(test_set), "--out", str(out), "--methods", "tsgrasp-1", "--scenes", "2",
          "--points-per-frame", "1500", "--workspace", "None", "--physics.no-enabled", "--consistency.no-enabled"])
    assert (out / "report.md").exists() and not (out / CACHE_DIR).exists()
