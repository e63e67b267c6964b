"""The table of scripts/noisy_from_inflated.sh: TSGrasp-1 and TSGrasp-4 trained on noisy depth from the same
start (the noisy-trained TSGrasp-1, inflated for the 4-D arm), beside the start itself and its plain
inflation, from the two `tsgrasp evaluate` reports of the same test frames (``clean/`` and ``underwater/``),
with paired bootstrap intervals on each lost share and on the differences (``eval.metrics.bootstrap_ap_lost``).

    python scripts/from_inflated_table.py --reports reports/noisy-training/from-inflated \
        --notes reports/noisy-training/from-inflated/notes.md

Writes ``README.md`` and ``from-inflated.png`` (AP clean and underwater per model) into ``--reports``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from ablation_table import method_numbers, table_main  # scripts/ is on sys.path when run as a script
from noisy_table import LOST_HEADER, lost_row, plot_clean_noisy, ratio_cell

from tsgrasp.eval.metrics import bootstrap_ap_lost
from tsgrasp.eval.physics import paired_success_difference
from tsgrasp.eval.report import read_frame_counts


def arms(tag: str) -> tuple[tuple, tuple]:
    """The four models and the four pairs of a report whose trained arms are ``{tag}-tsgrasp-1/-4``."""
    one, four = f"{tag}-tsgrasp-1", f"{tag}-tsgrasp-4"
    models = (("noisy-tsgrasp-1", "TSGrasp-1, noisy-trained (the start of both arms)", "start"),
              ("inflated-noisy-tsgrasp-1", "the start inflated to 4 frames, no more training", "start, 4-D"),
              (one, "TSGrasp-1, start + noisy training", "TSGrasp-1"),
              (four, "TSGrasp-4 (4-D), inflated start + noisy 4-D training", "TSGrasp-4"))
    pairs = ((four, one, "TSGrasp-4 − TSGrasp-1, after training (the issue's question)"),
             ("inflated-noisy-tsgrasp-1", "noisy-tsgrasp-1", "inflated start − start (the window alone)"),
             (four, "inflated-noisy-tsgrasp-1", "TSGrasp-4 − inflated start (what 4-D training did)"),
             (one, "noisy-tsgrasp-1", "TSGrasp-1 − start (what more 1-frame training did)"))
    return models, pairs


def report_tag(report: Path, kind: str = "noisy", model: str = "tsgrasp-4") -> str | None:
    """The arms' tag (``noisy2``, ``noisy3``, ... for ``kind`` noisy): the prefix of the report's
    ``{kind}N-{model}`` method; None if it has none (more than one is an error)."""
    names = json.loads((report / "metrics.json").read_text())["methods"]
    tags = [m.group(1) for n in names if (m := re.fullmatch(rf"({kind}\d+)-{model}", n))]
    if len(tags) > 1:
        raise SystemExit(f"{report}: expected one {kind}N-{model} method, got {sorted(names)}")
    return tags[0] if tags else None


def arms_tag(report: Path, kind: str = "noisy") -> str:
    """:func:`report_tag` of a report that must have the arms."""
    tag = report_tag(report, kind)
    if tag is None:
        names = json.loads((report / "metrics.json").read_text())["methods"]
        raise SystemExit(f"{report}: expected a {kind}N-tsgrasp-4 method, got {sorted(names)}")
    return tag


def rows(reports: Path) -> tuple[list[str], dict]:
    return pair_rows(reports, *arms(arms_tag(reports / "clean")))


def pair_rows(reports: Path, MODELS: tuple, PAIRS: tuple) -> tuple[list[str], dict]:
    """The lost-share table of ``MODELS`` ((method, label, short label), ...) and the differences and AP ratios
    of ``PAIRS`` ((first, second, label), ...) from ``reports/clean`` and ``reports/underwater``."""
    clean, noisy = reports / "clean", reports / "underwater"
    lost = bootstrap_ap_lost(read_frame_counts(clean), read_frame_counts(noisy))
    numbers = {n: {"clean": method_numbers(clean, n), "noisy": method_numbers(noisy, n), "short": short}
               for n, _, short in MODELS}
    lines = list(LOST_HEADER) + [lost_row(reports, n, label, numbers[n], lost) for n, label, _ in MODELS]
    lines += ["", "Difference in the share of AP lost (first minus second, percentage points; paired 95 % interval, "
              "below zero: the first loses less), and the AP ratio of the same two models (paired 95 %):", "",
              "| pair | lost share difference | AP ratio clean | AP ratio underwater |", "|---|---|---|---|"]
    for a, b, label in PAIRS:
        lo, hi = lost["diff_ci95"][f"{a}-{b}"]
        point = lost["lost"][a] - lost["lost"][b]
        lines.append(f"| {label} | {100 * point:+.1f} ({100 * lo:+.1f} to {100 * hi:+.1f}) | "
                     f"{ratio_cell(clean, a, b)} | {ratio_cell(noisy, a, b)} |")
    return lines + physics_pair_lines(clean, PAIRS), numbers


def physics_pair_lines(report: Path, pairs) -> list[str]:
    """A table of the physics success@1 difference of each pair ((first, second, label), ...) with its paired
    bootstrap interval over the report's frames, for the pairs whose trials were recorded frame by frame."""
    methods = json.loads((report / "metrics.json").read_text())["methods"]
    rows, frames = [], 0
    for a, b, label in pairs:
        pa, pb = methods[a].get("physics", {}), methods[b].get("physics", {})
        if "per_frame" in pa and "per_frame" in pb:
            d, lo, hi = paired_success_difference(pa, pb)
            frames = pa["frames"]
            rows.append(f"| {label} | {pa['success@1']:.3f} | {pb['success@1']:.3f} | "
                        f"{d:+.3f} ({lo:+.3f} to {hi:+.3f}) |")
    if not rows:
        return []
    return ["", f"Physics success@1 of each pair (`{report.name}/`, {frames} trials each) and its difference, first "
            "minus second, with a paired bootstrap 95 % interval over the frames both were tried on:", "",
            "| pair | first | second | difference (95 %) |", "|---|---|---|---|", *rows]


def plot(numbers: dict, path: Path) -> None:
    plot_numbers(numbers, "Noisy training from one start: AP with clean and noisy test depth", path)


def plot_numbers(numbers: dict, title: str, path: Path) -> None:
    """AP clean and underwater of each model of :func:`pair_rows`' numbers, under its short label."""
    plot_clean_noisy([m["short"] for m in numbers.values()], [m["clean"]["ap"] for m in numbers.values()],
                     [m["noisy"]["ap"] for m in numbers.values()], title, path, (7, 3.6), 8)


def main() -> None:
    head = ["# Issue 13: does 4-D training teach TSGrasp-4 to lose less to noise? Both arms from one start", "",
            "`scripts/noisy_from_inflated.sh`; TSGrasp-1 and TSGrasp-4 continued on noisy depth (`--sensor "
            "random`) for the same wall time, side by side, both from the noisy-trained TSGrasp-1 of "
            "`reports/noisy-training/` (inflated for the 4-D arm); `clean/` and `underwater/` are the `tsgrasp "
            "evaluate` reports of the same test scenes of unseen objects (see below) with clean depth and through "
            "the underwater-stereo sensor model (physics top-1 in MuJoCo where it was run).", ""]
    table_main(head, rows, plot, "from-inflated.png", "directory with clean/ and underwater/")


if __name__ == "__main__":
    main()
