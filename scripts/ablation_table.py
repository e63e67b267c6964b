"""Issue 13's ablation table: every training arm on the same held-out scenes, clean and under the
underwater-stereo sensor model, from `tsgrasp evaluate` reports (metrics.json).

    python scripts/ablation_table.py --out reports/ablation \
        --arm "frames 1 (continued)=tsgrasp-1@reports/cpu-models,reports/cpu-models-underwater" ...

Each arm is ``LABEL=METHOD@CLEAN_REPORT,NOISY_REPORT``; optional ``|MINUTES|STEPS`` appended to the label
documents its budget. Writes ``README.md`` (the table) and ``ablation.png`` (AP clean vs noisy per arm).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from tsgrasp.atomic import write_text_atomic  # noqa: E402
from tsgrasp.eval.report import at_threshold  # noqa: E402
from tsgrasp.viz import save_figure  # noqa: E402


def method_numbers(report: Path, method: str) -> dict:
    results = json.loads((report / "metrics.json").read_text())
    if method not in results["methods"]:
        raise SystemExit(f"{report}/metrics.json has no method {method!r}; it has {sorted(results['methods'])}")
    m = results["methods"][method]
    return {"ap": m["ap"], "coverage": at_threshold(results, m["coverage"]),
            "success": at_threshold(results, m["precision"]),
            "physics": m.get("physics", {}).get("success@1"), "scenes": results["frames"]}


def parse_arm(text: str) -> tuple[str, str, Path, Path]:
    label, rest = text.split("=", 1)
    method, reports = rest.split("@", 1)
    clean, noisy = reports.split(",", 1)
    return label, method, Path(clean), Path(noisy)


def fmt(x, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arm", action="append", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--notes", type=Path, default=None, help="markdown appended under the table")
    args = ap.parse_args()
    rows = []
    for text in args.arm:
        label, method, clean, noisy = parse_arm(text)
        c, n = method_numbers(clean, method), method_numbers(noisy, method)
        rows.append((label, method, c, n))
    lines = ["# Issue 13 ablation", "",
             f"Same {rows[0][2]['scenes']} held-out test scenes for every arm; *underwater* is the same scenes "
             "through the underwater-stereo sensor model (`tsgrasp evaluate --sensor underwater-stereo`). "
             "Physics: success of the top-1 grasp in MuJoCo (fingers open fully).", "",
             "| arm | method | AP clean | AP underwater | AP lost to noise | coverage@0.5 clean | success@0.5 clean "
             "| physics@1 clean | physics@1 underwater |", "|---|---|---|---|---|---|---|---|---|"]
    for label, method, c, n in rows:
        lost = (c["ap"] - n["ap"]) / c["ap"] if c["ap"] else None
        lines.append(f"| {label} | `{method}` | {fmt(c['ap'])} | {fmt(n['ap'])} | "
                     f"{fmt(None if lost is None else 100 * lost, 1)} % | {fmt(c['coverage'])} | {fmt(c['success'])} | "
                     f"{fmt(c['physics'], 2)} | {fmt(n['physics'], 2)} |")
    args.out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 3.8))
    x = range(len(rows))
    ax.bar([i - 0.2 for i in x], [r[2]["ap"] for r in rows], 0.4, label="clean")
    ax.bar([i + 0.2 for i in x], [r[3]["ap"] for r in rows], 0.4, label="underwater-stereo")
    ax.set_xticks(list(x), [r[0] for r in rows], rotation=20, ha="right", fontsize=8)
    ax.set(ylabel="AP (held-out scenes)", title="Ablation: AP clean vs noisy sensor")
    ax.legend()
    save_figure(fig, args.out / "ablation.png")
    write_readme(args.out, lines, args.notes, "ablation.png")


def write_readme(out: Path, lines: list[str], notes: Path | None, figure: str) -> None:
    """``out/README.md``: the table lines, then the notes file's text, then the figure; also printed."""
    if notes is not None:
        lines = [*lines, "", notes.read_text().strip()]
    lines = [*lines, "", f"![{Path(figure).stem}]({figure})"]
    write_text_atomic(out / "README.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


def table_main(head: list[str], build, plot, figure: str, reports_help: str) -> None:
    """The command line of a report-table script: ``--reports DIR [--notes FILE]``; ``build(reports)`` returns
    the table lines and the data ``plot(data, path)`` draws into ``reports/figure``. A notes file that does
    not exist yet (the first run of a script that makes the table) is skipped."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--reports", type=Path, required=True, help=reports_help)
    ap.add_argument("--notes", type=Path, default=None, help="markdown appended under the tables")
    args = ap.parse_args()
    lines, data = build(args.reports)
    plot(data, args.reports / figure)
    if args.notes is not None and not args.notes.exists():
        print(f"{args.notes}: no notes yet, the README has the tables only")
        args.notes = None
    write_readme(args.reports, head + lines, args.notes, figure)


if __name__ == "__main__":
    main()
