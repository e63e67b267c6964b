"""Issue 13's big-library table (scripts/big_library.sh): the continued and the shipped models on the same
147-object test scenes, without and with the physics hand check, from two `tsgrasp evaluate` reports that
each hold all of them (so every AP ratio has a paired bootstrap interval).

    python scripts/big_library_table.py --reports reports/big-library --notes reports/big-library/notes.md

Writes ``README.md`` and ``big-library.png`` (AP with its interval and physics@1 per model) into ``--reports``.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from ablation_table import fmt, method_numbers, table_main  # noqa: E402  (scripts/ is on sys.path when run as a script)

from tsgrasp.viz import save_figure  # noqa: E402

MODELS = (("tsgrasp-4", "TSGrasp-4 (4-D)"), ("tsgrasp-1", "TSGrasp-1"), ("contact-graspnet", "Contact-GraspNet"))
SHIPPED = "shipped-"
"""Prefix of the shipped models' records copied beside the continued ones."""
RATIOS = (("tsgrasp-4", "tsgrasp-1"), ("tsgrasp-4", "contact-graspnet"), ("tsgrasp-1", "contact-graspnet"))


def bootstrap(report: Path) -> dict:
    return json.loads((report / "metrics.json").read_text())["ap_bootstrap"]


def rows(reports: Path) -> tuple[list[str], dict]:
    plain, checked = reports / "all", reports / "all-hand-check"
    boot = bootstrap(plain)
    kinds = (("", "continued (shipped now)"), (SHIPPED, "before"))
    names = [(f"{prefix}{m}", f"{label}, {kind}") for prefix, kind in kinds for m, label in MODELS]
    numbers = {n: method_numbers(plain, n) for n, _ in names}
    hand = {n: method_numbers(checked, n)["physics"] for n, _ in names}
    lines = ["| model | AP | 95 % interval | coverage@0.5 | physics@1 | physics@1, hand check |",
             "|---|---|---|---|---|---|"]
    for n, label in names:
        lo, hi = boot["ap_ci95"][n]
        lines.append(f"| {label} | {fmt(numbers[n]['ap'])} | {lo:.3f}–{hi:.3f} | {fmt(numbers[n]['coverage'])} | "
                     f"{fmt(numbers[n]['physics'], 2)} | {fmt(hand[n], 2)} |")
    lines += ["", "AP ratios with paired 95 % intervals (the issue asks for ≥ 1.10 in the first two rows):", "",
              "| ratio | continued | before |", "|---|---|---|"]
    for a, b in RATIOS:
        cells = []
        for prefix in ("", SHIPPED):
            key = f"{prefix}{a}/{prefix}{b}"
            lo, hi = boot["ratio_ci95"][key]
            cells.append(f"{numbers[prefix + a]['ap'] / numbers[prefix + b]['ap']:.3f} ({lo:.3f}–{hi:.3f})")
        lines.append(f"| {a} / {b} | {cells[0]} | {cells[1]} |")
    lines += ["", "Continued over before, same model:", "", "| model | AP ratio (95 %) |", "|---|---|"]
    for m, label in MODELS:
        lo, hi = boot["ratio_ci95"][f"{m}/{SHIPPED}{m}"]
        lines.append(f"| {label} | {numbers[m]['ap'] / numbers[SHIPPED + m]['ap']:.3f} ({lo:.3f}–{hi:.3f}) |")
    return lines, {"numbers": numbers, "hand": hand, "boot": boot, "names": names}


def short(name: str) -> str:
    """A tick label: the model's abbreviation over 'now' or 'before'."""
    model = name.removeprefix(SHIPPED)
    abbrev = {"tsgrasp-4": "TSGrasp-4", "tsgrasp-1": "TSGrasp-1", "contact-graspnet": "CGN"}[model]
    return f"{abbrev}\n{'before' if name.startswith(SHIPPED) else 'now'}"


def plot(data: dict, path: Path) -> None:
    fig, (ax_ap, ax_ph) = plt.subplots(1, 2, figsize=(10, 3.8))
    names = data["names"]
    xs = range(len(names))
    aps = [data["numbers"][n]["ap"] for n, _ in names]
    errs = [[max(0.0, ap - data["boot"]["ap_ci95"][n][0]) for (n, _), ap in zip(names, aps, strict=True)],
            [max(0.0, data["boot"]["ap_ci95"][n][1] - ap) for (n, _), ap in zip(names, aps, strict=True)]]
    ax_ap.bar(xs, aps, yerr=errs, capsize=3, color=["C0", "C1", "C2"] * 2, alpha=0.9)
    ax_ap.set(ylabel="AP (95 % interval)", title="147 unseen objects, 100 scenes")
    width = 0.4
    ax_ph.bar([x - width / 2 for x in xs], [data["numbers"][n]["physics"] for n, _ in names], width, label="ranked")
    ax_ph.bar([x + width / 2 for x in xs], [data["hand"][n] for n, _ in names], width, label="hand check")
    ax_ph.set(ylabel="physics success@1", ylim=(0.5, 1.0))
    ax_ph.legend(fontsize=7)
    for ax in (ax_ap, ax_ph):
        ax.set_xticks(list(xs), [short(n) for n, _ in names], fontsize=7)
    save_figure(fig, path)


def main() -> None:
    head = ["# Issue 13: the three models continued on a 2 000-object library, tested on 147 unseen objects", "",
            "`scripts/big_library.sh`; each model fine-tuned from its shipped weights for the same wall time, side "
            "by side; `all/` and `all-hand-check/` are the `tsgrasp evaluate` reports (100 scenes, physics top-1 "
            "in MuJoCo, the second ranking only grasps whose fully open hand holds no observed point).", ""]
    table_main(head, rows, plot, "big-library.png", "directory with all/ and all-hand-check/")


if __name__ == "__main__":
    main()
