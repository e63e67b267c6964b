"""One Markdown row per `tsgrasp evaluate` report for the noisy trio (issue 13): AP of TSGrasp-4, TSGrasp-1 and
Contact-GraspNet, the paired ratios T4 / T1 and T4 / CGN (plain, and at one positive rate for CGN, which is scored
at its own points), coverage at 0.5 and physics top-1 success, all read from each report's ``metrics.json``.

    python scripts/trio_table.py --trio T4,T1,CGN REPORT[=LABEL] ... [--out FILE.md]

``--trio`` names the three methods as the reports call them (e.g. ``r2-t4,r2-t1,r2-cgn``); a report without one of
them is an error naming what it holds. Intervals are the reports' own paired bootstrap 95 % intervals.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tsgrasp.atomic import write_text_atomic

HEADER = ("| report | T4 | T1 | CGN | T4 / T1 (95 %) | T4 / CGN (95 %) | T4 / CGN at one positive rate (95 %) "
          "| coverage@0.5 T4 / T1 / CGN | physics@1 T4 / T1 / CGN |\n|---|---|---|---|---|---|---|---|---|")


def load_metrics(report: Path) -> dict:
    """``metrics.json`` of a `tsgrasp evaluate` report directory."""
    path = report / "metrics.json"
    if not path.is_file():
        raise SystemExit(f"{report}: expected a `tsgrasp evaluate` report directory with metrics.json, found none")
    return json.loads(path.read_text())


def method_ap(m: dict, report: Path, method: str) -> tuple[float, tuple[float, float]]:
    """AP and bootstrap 95 % interval of ``method`` in ``report``'s loaded metrics ``m``; a report without it is
    refused (a plot would silently skip a point)."""
    if method not in m["methods"]:
        raise SystemExit(f"{report}: expected method {method} in the report, found {sorted(m['methods'])}")
    lo, hi = m["ap_bootstrap"]["ap_ci95"][method]
    return m["methods"][method]["ap"], (lo, hi)


def read_metrics(report: Path, trio: tuple[str, str, str]) -> dict:
    """``metrics.json`` of ``report``, checked to hold all three methods."""
    m = load_metrics(report)
    missing = [name for name in trio if name not in m["methods"]]
    if missing:
        raise SystemExit(f"{report}: expected methods {', '.join(trio)}; {', '.join(missing)} missing "
                         f"(it holds {', '.join(m['methods'])})")
    return m


def ratio(m: dict, a: str, b: str, matched: bool = False) -> str:
    """``AP(a) / AP(b)`` with its paired interval, ``x.xxx (lo–hi)``."""
    key = "ap_matched" if matched else "ap"
    value = m["methods"][a][key] / m["methods"][b][key]
    lo, hi = m["ap_bootstrap"]["matched_ratio_ci95" if matched else "ratio_ci95"][f"{a}/{b}"]
    return f"{value:.3f} ({lo:.3f}–{hi:.3f})"


def summary_value(m: dict, method: str, key: str) -> float | None:
    """One method's entry of the report summary (None when the report did not measure it)."""
    for row in m["summary"]:
        if row["method"] == method:
            return row.get(key)
    return None


def joined(m: dict, trio: tuple[str, ...], key: str, digits: int) -> str:
    values = [summary_value(m, name, key) for name in trio]
    return "–" if all(v is None for v in values) else " / ".join(
        "–" if v is None else f"{v:.{digits}f}" for v in values)


def row(report: Path, label: str, trio: tuple[str, str, str]) -> str:
    """The Markdown row of one report."""
    m = read_metrics(report, trio)
    t4, t1, cgn = trio
    aps = [f"{m['methods'][name]['ap']:.3f}" for name in trio]
    cells = [label, *aps, ratio(m, t4, t1), ratio(m, t4, cgn), ratio(m, t4, cgn, matched=True),
             joined(m, trio, "coverage_at_0.5", 4), joined(m, trio, "physics_success@1", 3)]
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reports", nargs="+", help="report directories, each optionally =LABEL")
    parser.add_argument("--trio", required=True, help="T4,T1,CGN: the three method names in the reports")
    parser.add_argument("--out", type=Path, help="also write the table here")
    args = parser.parse_args(argv)
    trio = tuple(args.trio.split(","))
    if len(trio) != 3:
        raise SystemExit(f"--trio: expected three comma-separated method names, got {args.trio!r}")
    emit_table([HEADER], args.reports, lambda path, label: row(path, label, trio), args.out)


def emit_table(head: list[str], reports: list[str], make_row, out: Path | None) -> None:
    """Print ``head`` and one ``make_row(path, label)`` per ``REPORT[=LABEL]`` spec; also write them to ``out``."""
    lines = list(head)
    for spec in reports:
        path, _, label = spec.partition("=")
        lines.append(make_row(Path(path), label or Path(path).name))
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if out:
        write_text_atomic(out, text)


if __name__ == "__main__":
    main()
