"""scripts/trio_table.py: a report's row quotes its APs, paired ratios, coverage and physics; a report without one
of the three methods is refused with what it holds."""

import json

import pytest


def write_report(path, aps, matched):
    names = ("a4", "a1", "c")
    path.mkdir()
    metrics = {
        "methods": {n: {"ap": ap, "ap_matched": m} for n, ap, m in zip(names, aps, matched, strict=True)},
        "summary": [{"method": n, "coverage_at_0.5": 0.01 * i, "physics_success@1": 0.1 * i}
                    for i, n in enumerate(names, 1)],
        "ap_bootstrap": {"ratio_ci95": {"a4/a1": [1.1, 1.3], "a4/c": [1.5, 2.5]},
                         "matched_ratio_ci95": {"a4/c": [1.0, 1.4]}},
    }
    (path / "metrics.json").write_text(json.dumps(metrics))


def test_row_quotes_ratios_and_intervals(tmp_path, load_script):
    trio_table = load_script("trio_table")
    write_report(tmp_path / "r", aps=(0.24, 0.2, 0.12), matched=(0.24, 0.2, 0.2))
    out = tmp_path / "table.md"
    trio_table.main([f"{tmp_path / 'r'}=underwater", "--trio", "a4,a1,c", "--out", str(out)])
    line = out.read_text().splitlines()[-1]
    assert line.startswith("| underwater | 0.240 | 0.200 | 0.120 | 1.200 (1.100–1.300) | 2.000 (1.500–2.500) ")
    assert "| 1.200 (1.000–1.400) |" in line
    assert "0.0100 / 0.0200 / 0.0300" in line and "0.100 / 0.200 / 0.300" in line


def test_missing_method_names_what_the_report_holds(tmp_path, load_script):
    trio_table = load_script("trio_table")
    write_report(tmp_path / "r", aps=(0.3, 0.2, 0.1), matched=(0.3, 0.2, 0.1))
    with pytest.raises(SystemExit, match="x missing .*it holds a4, a1, c"):
        trio_table.main([str(tmp_path / "r"), "--trio", "a4,a1,x"])
