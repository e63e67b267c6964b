"""The table of scripts/clean_continue.sh: the shipped clean TSGrasp-1 and TSGrasp-4 continued on clean depth
for the same wall time, beside the shipped pair and Contact-GraspNet (clean5), or Contact-GraspNet continued to
their budget beside the three shipped models (clean6), from the two `tsgrasp evaluate` reports of one test set
(``clean/`` and ``underwater/``), with paired bootstrap intervals on AP ratios and lost shares.

    python scripts/clean_continued_table.py --reports reports/clean-continued/clean5/large \\
        --notes reports/clean-continued/clean5/notes.md

Writes ``README.md`` and ``clean-continued.png`` (AP clean and underwater per model) into ``--reports``.
"""

from __future__ import annotations

from pathlib import Path

from ablation_table import table_main  # scripts/ is on sys.path when run as a script
from from_inflated_table import arms_tag, pair_rows, plot_numbers, report_tag


def arms(tag: str) -> tuple[tuple, tuple]:
    """The five models and the pairs of a report whose continued arms are ``{tag}-tsgrasp-1/-4``."""
    one, four = f"{tag}-tsgrasp-1", f"{tag}-tsgrasp-4"
    models = (("shipped-tsgrasp-1", "TSGrasp-1, shipped (180 min)", "TSGrasp-1\nshipped"),
              ("shipped-tsgrasp-4", "TSGrasp-4 (4-D), shipped (180 min)", "TSGrasp-4\nshipped"),
              ("shipped-contact-graspnet", "Contact-GraspNet, shipped", "CGN\nshipped"),
              (one, "TSGrasp-1, shipped + more clean training", "TSGrasp-1\ncontinued"),
              (four, "TSGrasp-4 (4-D), shipped + more clean 4-D training", "TSGrasp-4\ncontinued"))
    pairs = ((four, one, "TSGrasp-4 − TSGrasp-1, continued (the issue's question)"),
             ("shipped-tsgrasp-4", "shipped-tsgrasp-1", "TSGrasp-4 − TSGrasp-1, shipped"),
             (four, "shipped-contact-graspnet", "TSGrasp-4 continued − Contact-GraspNet"),
             (four, "shipped-tsgrasp-4", "TSGrasp-4: continued − shipped"),
             (one, "shipped-tsgrasp-1", "TSGrasp-1: continued − shipped"))
    return models, pairs


def cgn_arms(tag: str) -> tuple[tuple, tuple]:
    """The four models and the pairs of a report whose continued arm is ``{tag}-contact-graspnet``, beside the
    shipped models (the TSGrasp pair already continued to the same budget)."""
    cgn = f"{tag}-contact-graspnet"
    models = (("shipped-tsgrasp-1", "TSGrasp-1, shipped (265 min)", "TSGrasp-1\nshipped"),
              ("shipped-tsgrasp-4", "TSGrasp-4 (4-D), shipped (265 min)", "TSGrasp-4\nshipped"),
              ("shipped-contact-graspnet", "Contact-GraspNet, shipped (180 min)", "CGN\n180 min"),
              (cgn, "Contact-GraspNet continued (265 min)", "CGN\n265 min"))
    pairs = (("shipped-tsgrasp-4", cgn, "TSGrasp-4 − Contact-GraspNet, equal budget (the question)"),
             ("shipped-tsgrasp-1", cgn, "TSGrasp-1 − Contact-GraspNet, equal budget"),
             ("shipped-tsgrasp-4", "shipped-tsgrasp-1", "TSGrasp-4 − TSGrasp-1, shipped"),
             (cgn, "shipped-contact-graspnet", "Contact-GraspNet: continued − shipped"))
    return models, pairs


def rows(reports: Path) -> tuple[list[str], dict]:
    clean = reports / "clean"
    cgn = report_tag(clean, "clean", "contact-graspnet")
    if cgn is not None and report_tag(clean, "clean") is None:
        return pair_rows(reports, *cgn_arms(cgn))
    return pair_rows(reports, *arms(arms_tag(clean, "clean")))


def plot(numbers: dict, path: Path) -> None:
    plot_numbers(numbers, "Clean training continued: AP with clean and noisy test depth", path)


def main() -> None:
    head = ["# Issue 13: clean training continued", "",
            "`scripts/clean_continue.sh`; shipped models continued on clean depth with the TSGrasp pair's last "
            "recipe (see the notes below for which, and for how long); `clean/` and `underwater/` are the `tsgrasp "
            "evaluate` reports of the same test scenes of unseen objects with clean depth and through the "
            "underwater-stereo sensor model (physics top-1 in MuJoCo where it was run).", ""]
    table_main(head, rows, plot, "clean-continued.png", "directory with clean/ and underwater/")


if __name__ == "__main__":
    main()
