"""scripts/operating_plot.py: section-12 tables are read across runs (a row's medians pooled per run), a marker
pairs a timing row with a report's AP, and a missing row, method or bad --point is refused."""

import json
from pathlib import Path

import pytest

TABLES = """## Run 1

| operating point | model | median ms | p95 ms | points per frame (cap / to the network) | scene AP (own points) |
|---|---|---|---|---|---|
| crop | a | 80 | 100 | 12000 / 12000 | 0.2 |
| crop | b | 200 | 250 | 12000 / 12000 | 0.3 |

Ratios of medians.

| operating point | TSGrasp-4 / TSGrasp-1 (<= 1.5) | TSGrasp-4 / CGN (<= 0.5) | TSGrasp-1 / CGN (<= 0.25) |
|---|---|---|---|
| crop | 1.3 ok | 0.6 MISSED | 0.4 MISSED |

## Run 2

| operating point | model | median ms | p95 ms | points per frame (cap / to the network) | scene AP (own points) |
|---|---|---|---|---|---|
| crop | a | 90 | 120 | 12000 / 12000 | 0.2 |
| crop | b | 190 | 240 | 12000 / 12000 | 0.3 |
"""


@pytest.fixture
def operating_plot(load_script, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))  # it imports trio_table
    return load_script("operating_plot")


def write_report(path: Path, aps: dict) -> Path:
    path.mkdir()
    metrics = {"methods": {n: {"ap": ap} for n, ap in aps.items()},
               "ap_bootstrap": {"ap_ci95": {n: [ap - 0.01, ap + 0.02] for n, ap in aps.items()}}}
    (path / "metrics.json").write_text(json.dumps(metrics))
    return path


def test_timings_pool_runs_and_markers_pair_them_with_ap(tmp_path, operating_plot):
    tables = tmp_path / "points.md"
    tables.write_text(TABLES)
    timings = operating_plot.read_timings(tables)
    assert timings == {("crop", "a"): [80.0, 90.0], ("crop", "b"): [200.0, 190.0]}  # the ratio table is skipped
    report = write_report(tmp_path / "r", {"m-a": 0.6})
    ms, ms_range, ap, ci = operating_plot.marker(timings, ("crop", "a"), report, "m-a")
    assert (ms, ms_range, ap) == (85.0, (80.0, 90.0), 0.6) and ci == pytest.approx((0.59, 0.62))
    out = tmp_path / "fig.png"
    operating_plot.main(["--timings", str(tables), "--point", f"crop|a={report}:m-a", "--out", str(out)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_missing_rows_methods_and_bad_points_are_refused(tmp_path, operating_plot):
    tables = tmp_path / "points.md"
    tables.write_text(TABLES)
    timings = operating_plot.read_timings(tables)
    report = write_report(tmp_path / "r", {"m-a": 0.6})
    with pytest.raises(SystemExit, match="expected a row 'crop' \\| 'c'"):
        operating_plot.marker(timings, ("crop", "c"), report, "m-a")
    with pytest.raises(SystemExit, match="expected method m-b in the report"):
        operating_plot.marker(timings, ("crop", "a"), report, "m-b")
    with pytest.raises(SystemExit, match="--point: expected POINT\\|MODEL=REPORT:METHOD"):
        operating_plot.parse_point("crop=r:m")
    empty = tmp_path / "empty.md"
    empty.write_text("no tables\n")
    with pytest.raises(SystemExit, match="expected tables of benchmarks/stream.py section 12"):
        operating_plot.read_timings(empty)
