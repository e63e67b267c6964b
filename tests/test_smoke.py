"""End to end on a fresh directory: generate 2 scenes → train a few steps → export → evaluate → plot.

Under a minute on an idle 2-core machine; pytest's ``--durations`` (pyproject addopts) prints its time instead of
a timed assertion, which failed whenever other work shared the machine."""

import json

from tsgrasp.data.generate import generate, write_preview
from tsgrasp.eval.consistency import ConsistencyConfig
from tsgrasp.eval.evaluate import EvaluateConfig, load_methods, run_evaluation
from tsgrasp.eval.physics import PhysicsEvalConfig
from tsgrasp.eval.report import write_report
from tsgrasp.model.pretrained import export_pretrained, load_pretrained
from tsgrasp.train import presets
from tsgrasp.train.trainer import TrainConfig, train

from .conftest import tiny_config
from .train.test_trainer import tiny_preset


def test_generate_train_evaluate_plot(tmp_path, monkeypatch):
    gen = tiny_config(tmp_path / "data", scenes=2, frames=4, split_fractions=(0.5, 0.0, 0.5))
    for _ in generate(gen):
        pass
    data = gen.out
    assert write_preview(data).exists()
    monkeypatch.setitem(presets.PRESETS, "tiny", lambda: tiny_preset(frames=4))
    summary = train(TrainConfig(data=data, preset="tiny", out=tmp_path / "run", max_steps=3, val_examples=0))
    assert summary["steps"] == 3
    weights = tmp_path / "weights"
    export_pretrained(tmp_path / "run", "tsgrasp-4", "# tiny\n", {"training": summary}, weights_dir=weights)
    model = load_pretrained("tsgrasp-4", weights_dir=weights)
    assert model.cfg.frames == 4
    cfg = EvaluateConfig(data=data, out=tmp_path / "report", methods=("tsgrasp-4",), scenes=2, points_per_frame=1500,
                         workspace=None, warmup=0, n_thresholds=50, consistency=ConsistencyConfig(scenes=1),
                         # three training steps: with the table check too, none of its grasps would be executed
                         physics=PhysicsEvalConfig(workers=1, fit_table=False))
    methods = load_methods(cfg.methods, lambda n: load_pretrained(n, weights_dir=weights))
    results = [r for *_, r in run_evaluation(cfg, methods)][-1]
    report = write_report(results, cfg.out)
    assert "tsgrasp-4" in report.read_text()
    metrics = json.loads((cfg.out / "metrics.json").read_text())
    assert metrics["frames"] >= 1 and metrics["methods"]["tsgrasp-4"]["physics"]["trials"] > 0
