"""Issue 13's viewpoint experiment table (scripts/viewpoint.sh): each arm on held-out scenes seen along the
paper's orbits (1-deg azimuth steps) and along wide orbits (10-deg steps), from `tsgrasp evaluate` reports.

    python scripts/viewpoint_table.py --reports reports/viewpoint --coverage coverage.md

Writes ``README.md`` (the table, the 4-frame / 1-frame ratios, the window-coverage table if given) and
``viewpoint.png`` (AP per arm on each test set) into ``--reports``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from ablation_table import fmt, method_numbers, write_readme  # noqa: E402  (scripts/ is on sys.path when run as a script)

from tsgrasp.viz import save_figure  # noqa: E402

KINDS = ("paper", "wide")
MODELS = (("t1", "TSGrasp-1"), ("t4", "TSGrasp-4 (4-D, inflated)"), ("t4c", "TSGrasp-4 (coarse fusion)"))
CGN = ("cgn", "wide", "Contact-GraspNet")
"""The one CGN arm: a single frame is distributed alike in both training sets (scripts/viewpoint.sh)."""


def table(reports: Path) -> tuple[list[str], dict]:
    arms = [(kind, m, label) for kind in KINDS for m, label in MODELS] + [(CGN[1], CGN[0], CGN[2])]
    numbers = {(kind, m, test): method_numbers(reports / f"{test}-test", f"{m}-{kind}")
               for kind, m, _ in arms for test in KINDS}
    lines = ["| trained on | model | AP paper test | AP wide test | coverage@0.5 own test | physics@1 own test |",
             "|---|---|---|---|---|---|"]
    for kind, m, label in arms:
        own = numbers[kind, m, kind]
        lines.append(f"| {kind} orbits | {label} | {fmt(numbers[kind, m, 'paper']['ap'])} | "
                     f"{fmt(numbers[kind, m, 'wide']['ap'])} | {fmt(own['coverage'])} | {fmt(own['physics'], 2)} |")
    lines += ["", "AP ratios on each test set, every TSGrasp model trained on that set's kind of orbit:", "",
              "| test set | 4-D inflated / TSGrasp-1 | coarse fusion / TSGrasp-1 | 4-D inflated / CGN | "
              "TSGrasp-1 / CGN |", "|---|---|---|---|---|"]
    for kind in KINDS:
        t1, t4, t4c = (numbers[kind, m, kind]["ap"] for m in ("t1", "t4", "t4c"))
        cgn = numbers[CGN[1], CGN[0], kind]["ap"]
        lines.append(f"| {kind} orbits | {t4 / t1:.3f} | {t4c / t1:.3f} | {t4 / cgn:.3f} | {t1 / cgn:.3f} |")
    return lines, numbers


SHIPPED = (("tsgrasp-1", "TSGrasp-1"), ("tsgrasp-4", "TSGrasp-4 (4-D)"),
           ("tsgrasp-4-coarse", "TSGrasp-4 (coarse fusion)"), ("contact-graspnet", "Contact-GraspNet"))


def shipped_table(reports: Path) -> list[str]:
    """The shipped models, before any fine-tuning, on the same test sets (``shipped-<kind>-test`` reports)."""
    if not all((reports / f"shipped-{kind}-test" / "metrics.json").exists() for kind in KINDS):
        return []
    n = {(m, kind): method_numbers(reports / f"shipped-{kind}-test", m) for m, _ in SHIPPED for kind in KINDS}
    lines = ["", "The shipped models as they are (issue 13's, trained on the 400-scene format-1 set), same test sets:",
             "",
             "| model | AP paper test | AP wide test | physics@1 paper test | physics@1 wide test |",
             "|---|---|---|---|---|"]
    for m, label in SHIPPED:
        lines.append(f"| {label} | {fmt(n[m, 'paper']['ap'])} | {fmt(n[m, 'wide']['ap'])} | "
                     f"{fmt(n[m, 'paper']['physics'], 2)} | {fmt(n[m, 'wide']['physics'], 2)} |")
    ratios = [f"{kind} test: 4-D / TSGrasp-1 {n['tsgrasp-4', kind]['ap'] / n['tsgrasp-1', kind]['ap']:.3f}, "
              f"4-D / CGN {n['tsgrasp-4', kind]['ap'] / n['contact-graspnet', kind]['ap']:.3f}" for kind in KINDS]
    return [*lines, "", "AP ratios of the shipped models: " + "; ".join(ratios) + "."]


def plot(numbers: dict, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for ax, test in zip(axes, KINDS, strict=True):
        for j, (m, label) in enumerate(MODELS):
            ax.bar([i + 0.27 * (j - 1) for i in range(len(KINDS))],
                   [numbers[kind, m, test]["ap"] for kind in KINDS], 0.27, label=label)
        ax.axhline(numbers[CGN[1], CGN[0], test]["ap"], color="k", ls="--", lw=1, label=CGN[2])
        ax.set_xticks(range(len(KINDS)), [f"trained on {k} orbits" for k in KINDS])
        ax.set(title=f"{test}-orbit test scenes", ylabel="AP" if test == KINDS[0] else None)
    axes[0].legend(fontsize=7)
    save_figure(fig, path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reports", type=Path, required=True, help="directory with paper-test/ and wide-test/")
    ap.add_argument("--coverage", type=Path, default=None, help="output of scripts/window_coverage.py")
    ap.add_argument("--notes", type=Path, default=None, help="markdown appended under the tables")
    args = ap.parse_args()
    lines, numbers = table(args.reports)
    scenes = numbers[KINDS[0], "t1", KINDS[0]]["scenes"]
    head = ["# Issue 13: does the 4-frame model gain when its frames show more?", "",
            f"{scenes} held-out scenes per test set (unseen objects), the same scenes seen along the paper's orbits "
            "(azimuth step N(0, 1 deg) per frame) and along wide ones (N(0, 10 deg)). Every TSGrasp arm is "
            "fine-tuned from the shipped TSGrasp-1 for the same number of steps, Contact-GraspNet from the shipped "
            "one for about the same wall time (`scripts/viewpoint.sh`). Physics: success of the top-1 grasp in "
            "MuJoCo.", ""]
    lines = head + lines + shipped_table(args.reports)
    if args.coverage is not None:
        lines += ["", "What the window adds (`scripts/window_coverage.py`, 5 mm = the label radius):", "",
                  args.coverage.read_text().strip()]
    plot(numbers, args.reports / "viewpoint.png")
    write_readme(args.reports, lines, args.notes, "viewpoint.png")


if __name__ == "__main__":
    main()
