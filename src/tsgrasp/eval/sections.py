"""Markdown sections of ``report.md``: AP ratios with their intervals, AP at one positive rate, physics,
opening widths and calibration, each a list of lines (empty when the results lack what it reports)."""

from __future__ import annotations

import numpy as np


def number(value: float | None, digits: int, why: str) -> str:
    """``value`` with ``digits`` decimals, or ``n/a (why)`` when it is missing or not finite: the report
    says why a metric is undefined instead of printing ``nan``."""
    if value is None or not np.isfinite(value):
        return f"n/a ({why})"
    return f"{value:.{digits}f}"


def why_undefined(results: dict, metric: str) -> str:
    """The reason a summary metric can be undefined, from what the results hold."""
    if metric == "ap":
        return "no positive points" if results.get("positive_rate", 0) == 0 else "no finite precision-recall point"
    return {"success_at_0.5": "no prediction above 0.5", "coverage_at_0.5": "no ground-truth contacts",
            "consistency": "no cells to compare", "physics": "no trials"}[metric]


def interval_cell(ci: list[float] | None) -> str:
    """``lo–hi`` of a bootstrap interval, or ``–`` where there is none or it is not finite."""
    return f"{ci[0]:.3f}–{ci[1]:.3f}" if ci and all(np.isfinite(ci)) else "–"


def ratio_pairs(results: dict, key: str) -> list[tuple[str, str]]:
    """Each method with every one listed after it (nn-spread entries left out) whose ratio ``key`` has an interval."""
    ratios = results.get("ap_bootstrap", {}).get(key, {})
    names = [n for n in results["methods"] if not n.endswith("(nn-spread)")]
    return [(a, b) for i, a in enumerate(names) for b in names[i + 1 :] if f"{a}/{b}" in ratios]


def ratio_section(results: dict) -> list[str]:
    """AP ratios of each method over those listed after it, with paired bootstrap intervals."""
    boot = results.get("ap_bootstrap", {})
    ratios = boot.get("ratio_ci95", {})
    pairs = ratio_pairs(results, "ratio_ci95")
    if not pairs:
        return []
    objects = results.get("test_objects")
    lines = ["", f"AP ratios with 95 % intervals from {boot['n_boot']} paired bootstrap resamples of the "
             f"{boot['frames']} test frames" + (f" ({objects} distinct objects)" if objects else "") +
             ": an interval that excludes 1 is a difference these scenes resolve.", "",
             "| ratio | AP ratio | 95 % interval |", "|---|---|---|"]
    for a, b in pairs:
        ap_a, ap_b = results["methods"][a]["ap"], results["methods"][b]["ap"]
        lines.append(f"| {a} / {b} | {ap_a / ap_b:.3f} | {interval_cell(ratios[f'{a}/{b}'])} |")
    return lines


def matched_section(results: dict) -> list[str]:
    """AP at the test set's positive rate, where some method was scored at points holding a different share."""
    ref, methods = results["positive_rate"], results["methods"]
    if not all("ap_matched" in m for m in methods.values()) or all(
            abs(m["positive_rate"] - ref) <= 1e-3 * ref for m in methods.values()):
        return []
    boot = results.get("ap_bootstrap", {})
    cis = boot.get("matched_ap_ci95", {})
    lines = ["", "## AP at one positive rate", "",
             "AP grows with the share of positives among the scored points, for the same ranking: a method scored "
             "at its own points (Contact-GraspNet) is graded on a different share than the dense methods. Below, "
             f"each method's precision rescaled to the test set's positive rate {ref:.4f} at the same recall and "
             "false-positive rate (calibrated precision, Siblini et al. 2020), so the APs compare rankings only; "
             "intervals from the same paired resamples as above.", "",
             "| method | positive rate at its scored points | AP | AP at the test set's rate | 95 % interval |",
             "|---|---|---|---|---|"]
    for name, m in methods.items():
        aps = " | ".join(number(m[k], 4, "no positives at its scored points") for k in ("ap", "ap_matched"))
        lines.append(f"| {name} | {m['positive_rate']:.4f} | {aps} | {interval_cell(cis.get(name))} |")
    ratios = boot.get("matched_ratio_ci95", {})
    pairs = ratio_pairs(results, "matched_ratio_ci95")
    if pairs:
        lines += ["", "| ratio at the test set's rate | AP ratio | 95 % interval |", "|---|---|---|"]
        for a, b in pairs:
            ap_a, ap_b = methods[a]["ap_matched"], methods[b]["ap_matched"]
            ratio = number(ap_a / ap_b if ap_b else float("nan"), 3, "an AP is undefined or zero")
            lines.append(f"| {a} / {b} | {ratio} | {interval_cell(ratios[f'{a}/{b}'])} |")
    return lines


def threads_clause(prov: dict) -> str:
    """The timing sentence's thread count: one number, or a range where threads=auto changed it."""
    used = prov.get("threads_used") or ([prov["threads"]] if "threads" in prov else [])
    if not used:
        return ""
    if len(used) == 1:
        return f" with {used[0]} torch thread(s)"
    return (f" with {used[0]}–{used[-1]} torch threads (threads=auto: the cores other processes left free, "
            "re-checked during the run)")


def checks_note(physics_cfg: dict) -> str:
    """Which checks ranked the executed grasps (``PhysicsEvalConfig``), as a clause starting with "; "."""
    note = ("; **hand check on**: only grasps whose open hand holds none of the newest frame's points are ranked "
            "(the default; `--physics.no-collision-check` turns it off)" if physics_cfg.get("collision_check") else
            "; no hand check (a grasp whose open hand sweeps through observed points is executed too; "
            "`--physics.no-collision-check` was given, or the run predates the check as a default)")
    if physics_cfg.get("table_check"):
        note += ("; **table check on**: only grasps whose open hand stays above the table top are ranked "
                 "(`--physics.table-check`, `SelectionConfig.support_z`)")
    elif physics_cfg.get("fit_table"):
        note += ("; **fitted table check on**: only grasps whose open hand stays above the support plane fitted "
                 "to the newest frame's points are ranked (the default, `SelectionConfig.fit_support`; "
                 "`--physics.no-fit-table` turns it off)")
    return note


def physics_section(results: dict) -> list[str]:
    """The MuJoCo top-k table, if the evaluation ran the physics trials."""
    rows = [(name, m["physics"]) for name, m in results["methods"].items() if "physics" in m]
    if not rows:
        return []
    ks = [k for k in rows[0][1] if k.startswith("success@")]
    cfg = results["config"].get("physics", {})
    lines = [
        "",
        "## Physics: executed grasps (MuJoCo, `tsgrasp.sim`)",
        "",
        "Per frame, each method's grasps are ranked by the streaming API's selection (no confidence threshold) "
        f"and the first {max(int(k.split('@')[1]) for k in ks)} are executed, each in a fresh copy of the scene: "
        "approach from 5–10 cm back, close with at most 40 N per finger, lift 0.2 m, shake. success@k = share "
        f"of the first k that hold (missing grasps count as failures); fingers open: {cfg.get('opening', 'max')}"
        + checks_note(cfg) + ".",
        "",
        "| method | " + " | ".join(ks) + " | trials | outcomes |",
        "|---|" + "---|" * len(ks) + "---|---|",
    ]
    for name, ph in rows:
        outcomes = ", ".join(f"{k} {v}" for k, v in ph["outcomes"].items())
        cells = " | ".join(number(ph[k], 3, why_undefined(results, "physics")) for k in ks)
        lines.append(f"| {name} | {cells} | {ph['trials']} | {outcomes} |")
    return lines


def width_section(results: dict) -> list[str]:
    rows = [(n, m["width"]) for n, m in results["methods"].items() if m.get("width", {}).get("n")]
    if not rows:
        return []
    lines = ["", "## Opening widths", "",
             "At each method's selected grasps whose point is a positive: the predicted opening against the "
             "ground-truth width at its contacts (the object's thickness there). A grasp predicted narrower "
             "than the object puts the far finger inside it when the gripper opens to the prediction.", "",
             "| method | grasps | median predicted (mm) | median ground truth (mm) | median abs. error (mm) | "
             "mean abs. error (mm) | narrower than the object |", "|---|---|---|---|---|---|---|"]
    for name, w in rows:
        lines.append(f"| {name} | {w['n']} | {w['median_pred_mm']:.1f} | {w['median_gt_mm']:.1f} | "
                     f"{w['median_abs_error_mm']:.1f} | {w['mean_abs_error_mm']:.1f} | {w['narrower_share']:.3f} |")
    return lines


def calibration_section(results: dict) -> list[str]:
    rows = [(n, m) for n, m in results["methods"].items() if "ece" in m]
    if not rows:
        return []
    lines = ["", "## Calibration", "",
             "Expected calibration error over 10 confidence bins at each method's scored points (0 = a confidence "
             "of c means a share c of positives); `threshold=0.5` in the streaming API means what it says only "
             "for a calibrated model. Temperature: the shipped one the confidence logits are divided by (fitted on "
             "the validation split, `eval.calibration`).", "",
             "| method | temperature | ECE | points with confidence ≥ 0.5 | their positive share |",
             "|---|---|---|---|---|"]
    for name, m in rows:
        c = np.asarray(m["reliability"], dtype=float)
        hi = c[len(c) // 2 :]
        share = number(hi[:, 2].sum() / hi[:, 0].sum() if hi[:, 0].sum() else float("nan"), 3,
                       "no point reached 0.5")
        temp = number(m["temperature"], 3, "") if "temperature" in m else "–"
        ece = number(m["ece"], 3, "no scored points")
        lines.append(f"| {name} | {temp} | {ece} | {int(hi[:, 0].sum())} | {share} |")
    return lines + ["", "![reliability](reliability.png)"]


def confidence_table(clutter: dict) -> list[str]:
    """Clutter attempts held / executed per confidence bin of the executed grasp (``clutter.by_confidence``),
    which says whether a method's failures are the grasps it was unsure of; empty for runs without it."""
    if not clutter or not all("by_confidence" in r for r in clutter.values()):
        return []
    bins = next(iter(clutter.values()))["by_confidence"]
    head = " | ".join(f"conf {b['low']:.2f}–{b['high']:.2f}" for b in bins)
    lines = ["", "Held / executed attempts by the executed grasp's confidence:", "", f"| method | {head} |",
             "|---|" + "---|" * len(bins)]
    for name, r in clutter.items():
        cells = " | ".join(f"{b['held']} / {b['attempts']}" + (f" ({100 * b['held'] / b['attempts']:.0f} %)"
                                                              if b["attempts"] else "") for b in r["by_confidence"])
        lines.append(f"| {name} | {cells} |")
    return lines
