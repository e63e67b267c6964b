"""AP of each named method against the points per frame its `tsgrasp evaluate` reports were run at (read from
each report's config), with the reports' bootstrap 95 % intervals, one panel per test set (reports/density).

    python scripts/density_plot.py --methods A,B,C --set LABEL=REPORT,REPORT,... [--set ...] --out FIG.png

Panels share the methods; a report without one of them is an error (the curves would silently skip a point).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from trio_table import load_metrics, method_ap  # noqa: E402

from tsgrasp.viz import save_figure  # noqa: E402


def curve(reports: list[Path], method: str) -> tuple[list[int], list[float], list[tuple[float, float]]]:
    """Points per frame, AP and AP interval of ``method`` in each report, by increasing points per frame."""
    rows = []
    for report in reports:
        m = load_metrics(report)
        ap, ci = method_ap(m, report, method)
        rows.append((int(m["config"]["points_per_frame"]), ap, ci))
    rows.sort()
    return [r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", required=True, help="comma-separated method names")
    ap.add_argument("--set", action="append", required=True, help="LABEL=REPORT,REPORT,...: one panel")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    panels = []
    for spec in args.set:
        label, sep, paths = spec.partition("=")
        if not sep or not paths:
            raise SystemExit(f"--set: expected LABEL=REPORT,REPORT,..., got {spec!r}")
        panels.append((label, [Path(p) for p in paths.split(",")]))
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    for ax, (label, reports) in zip(axes[0], panels, strict=True):
        for method in args.methods.split(","):
            x, y, ci = curve(reports, method)
            ax.errorbar(x, y, yerr=[[v - lo for v, (lo, _) in zip(y, ci, strict=True)],
                                    [hi - v for v, (_, hi) in zip(y, ci, strict=True)]],
                        marker="o", capsize=3, label=method)
        ax.set_xscale("log", base=2)
        ax.set_xticks(x, [str(v) for v in x])
        ax.set_xlabel("points per frame (inside the workspace)")
        ax.set_ylabel("AP")
        ax.set_title(label)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    save_figure(fig, args.out)
    print(f"figure written to {args.out}")


if __name__ == "__main__":
    main()
