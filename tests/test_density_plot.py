"""scripts/density_plot.py: each method's AP is read at the points per frame its report was run at, in increasing
order whatever order the reports are given in; a report without a named method, or a bad --set, is refused."""

import json
from pathlib import Path

import pytest


@pytest.fixture
def density_plot(load_script, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))  # it imports trio_table
    return load_script("density_plot")


def write_report(path: Path, points: int, aps: dict) -> Path:
    path.mkdir()
    metrics = {"config": {"points_per_frame": points}, "methods": {n: {"ap": ap} for n, ap in aps.items()},
               "ap_bootstrap": {"ap_ci95": {n: [ap - 0.01, ap + 0.02] for n, ap in aps.items()}}}
    (path / "metrics.json").write_text(json.dumps(metrics))
    return path


def test_curves_follow_points_per_frame_and_the_figure_is_written(tmp_path, density_plot):
    dense = write_report(tmp_path / "dense", 12000, {"a": 0.6, "b": 0.5})
    sparse = write_report(tmp_path / "sparse", 3000, {"a": 0.4, "b": 0.2})
    x, y, ci = density_plot.curve([dense, sparse], "b")
    assert x == [3000, 12000] and y == [0.2, 0.5]
    assert ci == [pytest.approx((0.19, 0.22)), pytest.approx((0.49, 0.52))]
    out = tmp_path / "fig.png"
    density_plot.main(["--methods", "a,b", "--set", f"one={dense},{sparse}", "--set", f"two={dense}",
                       "--out", str(out)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_missing_method_and_a_bad_set_are_refused(tmp_path, density_plot):
    r = write_report(tmp_path / "r", 3000, {"a": 0.4})
    with pytest.raises(SystemExit, match="expected method b in the report, found \\['a'\\]"):
        density_plot.curve([r], "b")
    with pytest.raises(SystemExit, match="--set: expected LABEL=REPORT"):
        density_plot.main(["--methods", "a", "--set", str(r), "--out", str(tmp_path / "f.png")])
