"""One Markdown row per `tsgrasp evaluate` report: AP, coverage at 0.5 and physics top-1 success of the named
methods, and the paired AP ratios asked for, each with the report's own paired bootstrap 95 % interval.

    python scripts/pairs_table.py --methods A,B,C --pairs A/B,A/C REPORT[=LABEL] ... [--out FILE.md]

A method a report does not hold shows as "–" (e.g. a test set scored without the shipped models); a pair whose
methods a report lacks is the same; a report that holds none of the named methods is an error.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from trio_table import emit_table, load_metrics, summary_value


def read_report(report: Path, methods: tuple[str, ...]) -> dict:
    m = load_metrics(report)
    if not any(name in m["methods"] for name in methods):
        raise SystemExit(f"{report}: holds none of {', '.join(methods)} (it holds {', '.join(m['methods'])})")
    return m


def pair_cell(m: dict, pair: str) -> str:
    a, b = pair.split("/")
    if a not in m["methods"] or b not in m["methods"]:
        return "–"
    lo, hi = m["ap_bootstrap"]["ratio_ci95"][pair]
    return f"{m['methods'][a]['ap'] / m['methods'][b]['ap']:.3f} ({lo:.3f}–{hi:.3f})"


def method_cell(m: dict, names: tuple[str, ...], value) -> str:
    cells = ["–" if n not in m["methods"] or value(n) is None else value(n) for n in names]
    return "–" if all(c == "–" for c in cells) else " / ".join(cells)


def row(report: Path, label: str, methods: tuple[str, ...], pairs: tuple[str, ...]) -> str:
    m = read_report(report, methods)
    aps = method_cell(m, methods, lambda n: f"{m['methods'][n]['ap']:.3f}")
    cover = method_cell(m, methods, lambda n: _fmt(summary_value(m, n, "coverage_at_0.5"), 4))
    physics = method_cell(m, methods, lambda n: _fmt(summary_value(m, n, "physics_success@1"), 3))
    return "| " + " | ".join([label, aps, *(pair_cell(m, p) for p in pairs), cover, physics]) + " |"


def _fmt(v: float | None, digits: int) -> str | None:
    return None if v is None else f"{v:.{digits}f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reports", nargs="+", help="report directories, each optionally =LABEL")
    parser.add_argument("--methods", required=True, help="comma-separated method names, the AP columns' order")
    parser.add_argument("--pairs", required=True, help="comma-separated A/B ratios of methods named in --methods")
    parser.add_argument("--out", type=Path, help="also write the table here")
    args = parser.parse_args(argv)
    methods, pairs = tuple(args.methods.split(",")), tuple(args.pairs.split(","))
    for p in pairs:
        if p.count("/") != 1 or any(side not in methods for side in p.split("/")):
            raise SystemExit(f"--pairs: expected A/B with both in --methods ({args.methods}), got {p!r}")
    names = " / ".join(methods)
    head = ["| report | AP " + names + " | " + " | ".join(f"{p} (95 %)" for p in pairs)
            + f" | coverage@0.5 {names} | physics@1 {names} |",
            "|---" * (4 + len(pairs)) + "|"]
    emit_table(head, args.reports, lambda path, label: row(path, label, methods, pairs), args.out)


if __name__ == "__main__":
    main()
