"""scripts/pairs_table.py: a row quotes the named methods' APs, coverage and physics and each asked-for paired ratio
with its interval; what a report lacks shows as "–"; a pair outside --methods or a report without any is refused."""

import json
from pathlib import Path

import pytest


@pytest.fixture
def pairs_table(load_script, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))  # it imports trio_table
    return load_script("pairs_table")


def write_report(path, aps: dict, ratios: dict):
    path.mkdir()
    metrics = {
        "methods": {n: {"ap": ap} for n, ap in aps.items()},
        "summary": [{"method": n, "coverage_at_0.5": 0.01 * i, "physics_success@1": 0.1 * i}
                    for i, n in enumerate(aps, 1)],
        "ap_bootstrap": {"ratio_ci95": ratios},
    }
    (path / "metrics.json").write_text(json.dumps(metrics))


def test_rows_quote_ratios_and_dash_what_a_report_lacks(tmp_path, pairs_table):
    write_report(tmp_path / "many", {"d": 0.33, "p": 0.3, "one": 0.3}, {"d/one": [1.05, 1.15], "d/p": [1.0, 1.2]})
    write_report(tmp_path / "large", {"d": 0.22, "p": 0.2}, {"d/p": [1.02, 1.18]})
    out = tmp_path / "t.md"
    pairs_table.main([f"{tmp_path / 'many'}=many", f"{tmp_path / 'large'}=large", "--methods", "d,p,one",
                      "--pairs", "d/one,d/p", "--out", str(out)])
    lines = out.read_text().splitlines()
    assert lines[0].startswith("| report | AP d / p / one | d/one (95 %) | d/p (95 %) |")
    assert lines[2] == ("| many | 0.330 / 0.300 / 0.300 | 1.100 (1.050–1.150) | 1.100 (1.000–1.200) "
                        "| 0.0100 / 0.0200 / 0.0300 | 0.100 / 0.200 / 0.300 |")
    assert lines[3].startswith("| large | 0.220 / 0.200 / – | – | 1.100 (1.020–1.180) |")


def test_bad_pairs_and_foreign_reports_are_refused(tmp_path, pairs_table):
    write_report(tmp_path / "r", {"a": 0.3}, {})
    with pytest.raises(SystemExit, match="--pairs: expected A/B with both in --methods"):
        pairs_table.main([str(tmp_path / "r"), "--methods", "a,b", "--pairs", "a/c"])
    with pytest.raises(SystemExit, match="holds none of x, y .*it holds a"):
        pairs_table.main([str(tmp_path / "r"), "--methods", "x,y", "--pairs", "x/y"])
