"""AP against time per frame: each shipped model at an operating point, its milliseconds from the tables of
`benchmarks/stream.py` section 12 (every run in a saved log or report; the point is the median of the runs'
medians, the bar their range) and its AP from a `tsgrasp evaluate` report (bar: the report's bootstrap 95 %
interval). One figure for choosing between speed and accuracy (reports/density/operating-points.png).

    python scripts/operating_plot.py --timings reports/density/operating-points.md \\
        --point "POINT|MODEL=REPORT:METHOD" [--point ...] --out FIG.png

POINT and MODEL are a row of the timing tables (its first two cells); METHOD is the name the model was scored
under in REPORT. A row or method that is not there is an error (a silently missing marker would misread).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from trio_table import load_metrics, method_ap  # noqa: E402

from tsgrasp.viz import save_figure  # noqa: E402

HEADER = "| operating point | model | median ms |"


def read_timings(path: Path) -> dict[tuple[str, str], list[float]]:
    """Median ms of every (operating point, model) row of every section-12 table in ``path``, one per run."""
    rows: dict[tuple[str, str], list[float]] = {}
    in_table = False
    for line in path.read_text().splitlines():
        if line.startswith(HEADER):
            in_table = True
            continue
        if in_table and not line.startswith("|"):
            in_table = False
        if in_table and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows.setdefault((cells[0], cells[1]), []).append(float(cells[2]))
    if not rows:
        raise SystemExit(f"{path}: expected tables of benchmarks/stream.py section 12 (header '{HEADER}'), found none")
    return rows


def parse_point(spec: str) -> tuple[tuple[str, str], Path, str]:
    """``POINT|MODEL=REPORT:METHOD`` -> ((point, model), report, method)."""
    row, sep, target = spec.partition("=")
    point, bar, model = row.partition("|")
    report, colon, method = target.rpartition(":")
    if not (sep and bar and colon and point and model and report and method):
        raise SystemExit(f"--point: expected POINT|MODEL=REPORT:METHOD, got {spec!r}")
    return (point, model), Path(report), method


def marker(timings: dict, row: tuple[str, str], report: Path, method: str) -> tuple[float, tuple, float, tuple]:
    """(ms, (ms lo, ms hi), AP, (AP lo, AP hi)) of one model at one operating point."""
    if row not in timings:
        raise SystemExit(f"timings: expected a row {row[0]!r} | {row[1]!r}, found {sorted(timings)}")
    ap, ci = method_ap(load_metrics(report), report, method)
    ms = timings[row]
    return statistics.median(ms), (min(ms), max(ms)), ap, ci


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--timings", type=Path, required=True, help="a log or report with section-12 tables")
    ap.add_argument("--point", action="append", required=True, help="POINT|MODEL=REPORT:METHOD (repeatable)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--title", default="AP against time per frame")
    args = ap.parse_args(argv)
    timings = read_timings(args.timings)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for spec in args.point:
        row, report, method = parse_point(spec)
        ms, (ms_lo, ms_hi), y, (lo, hi) = marker(timings, row, report, method)
        ax.errorbar([ms], [y], xerr=[[ms - ms_lo], [ms_hi - ms]], yerr=[[y - lo], [hi - y]], marker="o", capsize=3)
        ax.annotate(f"{row[1]}\n({row[0]})", (ms, y), textcoords="offset points", xytext=(6, 4), fontsize=7)
    ax.set_xlabel("ms per frame (median of the runs' medians; bar: their range)")
    ax.set_ylabel("AP (bar: 95 % interval)")
    ax.set_title(args.title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, args.out)
    print(f"figure written to {args.out}")


if __name__ == "__main__":
    main()
