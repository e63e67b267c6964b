"""Recompute the AP bootstrap (plain and at one positive rate) of `tsgrasp evaluate` reports from their saved
per-frame counts and rewrite the reports, without running the models again.

    python scripts/rescore_matched.py reports/clean-continued/clean5/many/clean ...

For reports written by a tsgrasp whose matched-AP intervals held the reference rate fixed across resamples
(2026-12-17, before `bootstrap_ap` took a reference method): the reference is now the resample's own share
of positives at every point, so a dense method's matched interval is its plain one. Needs ``frame_counts.npz``
with the points column (reports from 2026-12-17 on).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tsgrasp.eval.metrics import bootstrap_ap, reference_method
from tsgrasp.eval.report import read_frame_counts, write_report


def rescore(report: Path) -> None:
    results = json.loads((report / "metrics.json").read_text())
    results.pop("summary", None)  # write_report derives it again
    counts = read_frame_counts(report)
    if any(c.shape[-1] < 4 for c in counts.values()):
        raise SystemExit(f"{report}: frame_counts.npz has no points column; re-run the evaluation")
    results["frame_counts"] = counts
    reference = reference_method(counts, results["scored_points"])
    results["ap_bootstrap"] = bootstrap_ap(counts, seed=results["config"]["seed"], reference=reference)
    print(f"rewrote {write_report(results, report)} (reference {reference})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("reports", type=Path, nargs="+")
    for report in ap.parse_args().reports:
        rescore(report)


if __name__ == "__main__":
    main()
