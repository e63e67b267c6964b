"""Issue 13's noise table (scripts/noisy_big_library.sh): how much AP each model loses to the underwater-stereo
sensor model, clean-trained (shipped) and noisy-trained, from two `tsgrasp evaluate` reports of the same test
frames (``clean/`` and ``underwater/``), with paired bootstrap intervals on each lost share and on the
differences between models (``eval.metrics.bootstrap_ap_lost``).

    python scripts/noisy_table.py --reports reports/noisy-training --notes reports/noisy-training/notes.md

Writes ``README.md`` and ``noisy-training.png`` (AP clean and underwater per model) into ``--reports``.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from ablation_table import fmt, method_numbers, table_main  # noqa: E402  (scripts/ is on sys.path when run as a script)

from tsgrasp.eval.metrics import bootstrap_ap_lost  # noqa: E402
from tsgrasp.eval.report import read_frame_counts  # noqa: E402
from tsgrasp.viz import save_figure  # noqa: E402

MODELS = (("tsgrasp-4", "TSGrasp-4 (4-D)"), ("tsgrasp-1", "TSGrasp-1"), ("contact-graspnet", "Contact-GraspNet"))
KINDS = (("", "clean-trained (shipped)"), ("noisy-", "noisy-trained"))
PAIRS = (("tsgrasp-4", "tsgrasp-1"), ("tsgrasp-4", "contact-graspnet"), ("tsgrasp-1", "contact-graspnet"))


def ap_interval(report: Path, name: str) -> str:
    lo, hi = json.loads((report / "metrics.json").read_text())["ap_bootstrap"]["ap_ci95"][name]
    return f"{lo:.3f}–{hi:.3f}"


def ratio_cell(report: Path, a: str, b: str) -> str:
    results = json.loads((report / "metrics.json").read_text())
    lo, hi = results["ap_bootstrap"]["ratio_ci95"][f"{a}/{b}"]
    return f"{results['methods'][a]['ap'] / results['methods'][b]['ap']:.3f} ({lo:.3f}–{hi:.3f})"


LOST_HEADER = ["| model | AP clean (95 %) | AP underwater (95 %) | AP lost to noise (95 %) | coverage@0.5 clean / "
               "underwater | physics@1 clean / underwater |", "|---|---|---|---|---|---|"]


def lost_row(reports: Path, n: str, label: str, numbers: dict, lost: dict) -> str:
    """One model's row under :data:`LOST_HEADER`; ``numbers`` its clean and noisy ``method_numbers``, ``lost``
    the ``bootstrap_ap_lost`` of the two reports."""
    c, u = numbers["clean"], numbers["noisy"]
    lo, hi = lost["lost_ci95"][n]
    return (f"| {label} | {fmt(c['ap'])} ({ap_interval(reports / 'clean', n)}) | {fmt(u['ap'])} "
            f"({ap_interval(reports / 'underwater', n)}) | {100 * lost['lost'][n]:.1f} % ({100 * lo:.1f}–"
            f"{100 * hi:.1f}) | {fmt(c['coverage'])} / {fmt(u['coverage'])} | {fmt(c['physics'], 2)} / "
            f"{fmt(u['physics'], 2)} |")


def rows(reports: Path) -> tuple[list[str], dict]:
    clean, noisy = reports / "clean", reports / "underwater"
    names = [(f"{prefix}{m}", f"{label}, {kind}") for prefix, kind in KINDS for m, label in MODELS]
    lost = bootstrap_ap_lost(read_frame_counts(clean), read_frame_counts(noisy))
    numbers = {n: {"clean": method_numbers(clean, n), "noisy": method_numbers(noisy, n)} for n, _ in names}
    lines = list(LOST_HEADER)
    lines += [lost_row(reports, n, label, numbers[n], lost) for n, label in names]
    lines += ["", "Difference in the share of AP lost (first minus second, percentage points; paired 95 % interval, "
              "below zero: the first loses less). The issue asks TSGrasp-4 to lose less than TSGrasp-1:", "",
              "| pair | clean-trained | noisy-trained |", "|---|---|---|"]
    for a, b in PAIRS:
        cells = []
        for prefix, _ in KINDS:
            key = f"{prefix}{a}-{prefix}{b}"
            lo, hi = lost["diff_ci95"][key]
            point = lost["lost"][prefix + a] - lost["lost"][prefix + b]
            cells.append(f"{100 * point:+.1f} ({100 * lo:+.1f} to {100 * hi:+.1f})")
        lines.append(f"| {a} − {b} | {cells[0]} | {cells[1]} |")
    lines += ["", "What noisy training buys and costs, same model (AP ratio noisy- / clean-trained, paired 95 %):",
              "", "| model | clean test depth | underwater test depth |", "|---|---|---|"]
    for m, label in MODELS:
        cells = [ratio_cell(report, f"noisy-{m}", m) for report in (clean, noisy)]
        lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
    return lines, {"numbers": numbers, "names": names}


def plot_clean_noisy(labels: list[str], clean: list[float], noisy: list[float], title: str, path: Path,
                     size: tuple[float, float] = (8, 3.6), fontsize: int = 7) -> None:
    """AP per model, clean and underwater-stereo test depth side by side."""
    fig, ax = plt.subplots(figsize=size)
    xs = range(len(labels))
    ax.bar([x - 0.2 for x in xs], clean, 0.4, label="clean")
    ax.bar([x + 0.2 for x in xs], noisy, 0.4, label="underwater-stereo")
    ax.set_xticks(list(xs), labels, fontsize=fontsize)
    ax.set(ylabel="AP", title=title)
    ax.legend(fontsize=7)
    save_figure(fig, path)


def plot(data: dict, path: Path) -> None:
    names = [n for n, _ in data["names"]]
    abbrev = {"tsgrasp-4": "TSGrasp-4", "tsgrasp-1": "TSGrasp-1", "contact-graspnet": "CGN"}
    labels = [f"{abbrev[n.removeprefix('noisy-')]}\n{'noisy' if n.startswith('noisy-') else 'clean'}-trained"
              for n in names]
    plot_clean_noisy(labels, [data["numbers"][n]["clean"]["ap"] for n in names],
                     [data["numbers"][n]["noisy"]["ap"] for n in names],
                     "147 unseen objects, 100 scenes: AP with clean and noisy test depth", path)


def main() -> None:
    head = ["# Issue 13: AP lost to a noisy sensor, clean- and noisy-trained models, 147 unseen objects", "",
            "`scripts/noisy_big_library.sh`; the shipped models and the same models continued on noisy depth "
            "(`--sensor random`) for the same wall time, side by side; `clean/` and `underwater/` are the "
            "`tsgrasp evaluate` reports of the same 100 test scenes with clean depth and through the "
            "underwater-stereo sensor model (physics top-1 in MuJoCo).", ""]
    table_main(head, rows, plot, "noisy-training.png", "directory with clean/ and underwater/")


if __name__ == "__main__":
    main()
