"""The evaluation report: PNG figures, CSV/JSON numbers and ``report.md`` embedding them."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, write_text_atomic
from ..viz import plt, save_figure
from .sections import (
    calibration_section,
    checks_note,
    confidence_table,
    interval_cell,
    matched_section,
    number,
    physics_section,
    ratio_section,
    threads_clause,
    why_undefined,
    width_section,
)

COLORS = {"tsgrasp-4": "tab:blue", "tsgrasp-1": "tab:orange", "contact-graspnet": "tab:green"}
MIN_TIMED_FRAMES = 5
"""Timings from fewer frames are flagged in the report: a mean of 2 frames says little."""


def timing(mean: float, std: float, n: int | None) -> str:
    """``mean ± std`` seconds, flagged when it comes from fewer than :data:`MIN_TIMED_FRAMES` frames."""
    if not n:
        return "n/a (no timed frames after the warm-up)"
    cell = f"{mean:.3f} ± {std:.3f}"
    return cell if n >= MIN_TIMED_FRAMES else f"{cell} (only {n} timed frame{'s' if n > 1 else ''}: too few)"


def finite_json(value):
    """``value`` with NaN/inf floats replaced by None: ``json.dumps`` would write ``NaN``, which is not JSON."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


def plot_pr(results: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for name, m in results["methods"].items():
        ap = number(m["ap"], 3, why_undefined(results, "ap"))
        ax.plot(m["recall"], m["precision"], label=f"{name} (AP {ap})", color=COLORS.get(name))
    ax.axhline(results["positive_rate"], color="gray", ls=":", label=f"base rate {results['positive_rate']:.3f}")
    if results["positive_rate"] == 0:
        ax.text(0.5, 0.5, "no positive points: AP undefined", ha="center", transform=ax.transAxes)
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1), title="Precision–recall (Fig. 3)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_sc(results: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for name, m in results["methods"].items():
        ax.plot(m["coverage"], m["precision"], label=name, color=COLORS.get(name))
    bound = results["coverage_upper_bound"]
    if np.isfinite(bound):
        ax.axvline(bound, color="gray", ls="--", label=f"visible-point bound {bound:.3f}")
    ax.set(xlabel="coverage", ylabel="success", xlim=(0, 1), ylim=(0, 1), title="Success–coverage (Fig. 4)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_timing(results: dict, path: Path) -> Path:
    names = list(results["methods"])
    mean = [results["methods"][n]["time_mean_s"] for n in names]
    std = [results["methods"][n]["time_std_s"] for n in names]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.bar(names, mean, yerr=std, color=[COLORS.get(n, "gray") for n in names], capsize=6)
    ax.set(ylabel="seconds per frame", title="Inference time (Fig. 5), this CPU")
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)


def write_curves_csv(results: dict, path: Path) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "threshold", "precision", "recall", "coverage"])
        for name, m in results["methods"].items():
            for row in zip(results["thresholds"], m["precision"], m["recall"], m["coverage"], strict=True):
                w.writerow([name, *row])


def at_threshold(results: dict, values: list[float], th: float = 0.5) -> float:
    """A curve's value at exactly the threshold ``th`` (``metrics.thresholds`` always includes 0.5)."""
    hit = np.flatnonzero(np.isclose(np.asarray(results["thresholds"]), th, rtol=0, atol=1e-12))
    if not len(hit):
        raise ValueError(f"the curves were not computed at threshold {th}")
    return float(values[int(hit[0])])


def summary_rows(results: dict) -> list[dict]:
    rows = []
    for name, m in results["methods"].items():
        row = {"method": name, "ap": m["ap"], "time_mean_s": m["time_mean_s"], "time_std_s": m["time_std_s"],
               "time_n": m.get("time_n"),
               "success_at_0.5": at_threshold(results, m["precision"]),
               "coverage_at_0.5": at_threshold(results, m["coverage"])}
        for key, value in m.get("physics", {}).items():
            if key.startswith("success@"):
                row[f"physics_{key}"] = value
        cons = results.get("consistency", {}).get(name)
        if cons:
            row.update({"consistency_rmse": cons["rmse"], "consistency_rmse_shared": cons["rmse_shared"]})
        rows.append(row)
    return rows


FRAME_COUNTS = "frame_counts.npz"
"""Per method and test frame its ``pr_counts`` ``(F, T, 3)``: what paired bootstraps across reports resample."""


def write_frame_counts(frame_counts: dict[str, np.ndarray], path: Path) -> None:
    names = list(frame_counts)
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, names=np.array(names), counts=np.stack([frame_counts[n] for n in names]))


def read_frame_counts(report: Path) -> dict[str, np.ndarray]:
    """The per-frame counts a report directory's ``frame_counts.npz`` holds, by method name."""
    path = Path(report) / FRAME_COUNTS
    if not path.exists():
        raise FileNotFoundError(f"{path}: no per-frame counts; expected a report of `tsgrasp evaluate` "
                                f"(reports written before frame_counts.npz existed lack it: re-run the evaluation)")
    with np.load(path, allow_pickle=False) as f:
        return {str(n): c for n, c in zip(f["names"], f["counts"], strict=True)}


def write_report(results: dict, out: Path) -> Path:
    """Write every figure and table under ``out``; returns the path of ``report.md``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plot_pr(results, out / "precision_recall.png")
    plot_sc(results, out / "success_coverage.png")
    plot_timing(results, out / "inference_time.png")
    if all("reliability" in m for m in results["methods"].values()):
        plot_reliability(results, out / "reliability.png")
    write_curves_csv(results, out / "curves.csv")
    rows = summary_rows(results)
    arrays = results.get("frame_counts", {})
    if arrays:
        write_frame_counts(arrays, out / FRAME_COUNTS)
    plain = {k: v for k, v in results.items() if k != "frame_counts"}
    write_text_atomic(out / "metrics.json", json.dumps(finite_json({"summary": rows, **plain}), indent=1))
    cfg = results["config"]
    lines = [
        "# tsgrasp evaluation report",
        "",
        f"{results['frames']} held-out test frames (each the newest frame of a 4-frame window"
        + (f"; {results['test_objects']} distinct objects" if results.get("test_objects") else "") + "), "
        f"{results['scored_points']:,} scored points, positive rate {results['positive_rate']:.4f}; "
        f"{cfg['points_per_frame']} points per frame, workspace crop {cfg['workspace']}, seed {cfg['seed']}"
        + (f"; depth through the **{cfg['sensor']}** sensor model" if cfg.get("sensor", "none") != "none" else "")
        + ".",
        "TSGrasp-4 sees the 4-frame window, TSGrasp-1 and Contact-GraspNet the newest frame; all are scored on the "
        "newest frame's points (labels: within 5 mm of a contact of a positive scene grasp). Curves sum counts over "
        "frames (micro average)."
        + (" A name ending in @still is that model on its window's newest frame repeated in every slot (the "
           "same points, no older frame): what the older frames add is its ratio to the plain name."
           if any(m.endswith("@still") for m in results["methods"]) else "")
        + (" A name ending in @newestK is that model on the newest K frames of its window alone, in the window's "
           "last K slots (a stream's first pushes)." if any("@newest" in m for m in results["methods"]) else ""),
        "",
        "| method | AP | AP 95 % interval | success @ 0.5 | coverage @ 0.5 | time per frame (s) "
        "| consistency RMSE (all cells) | RMSE (shared cells) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    boot = results.get("ap_bootstrap", {})
    for r in rows:
        cons = " | ".join(number(r[k], 4, why_undefined(results, "consistency")) if k in r else "–"
                          for k in ("consistency_rmse", "consistency_rmse_shared"))
        ci_cell = interval_cell(boot.get("ap_ci95", {}).get(r["method"]))
        scores = " | ".join([number(r["ap"], 4, why_undefined(results, "ap")), ci_cell] +
                            [number(r[k], 4, why_undefined(results, k)) for k in ("success_at_0.5", "coverage_at_0.5")])
        time_cell = timing(r["time_mean_s"], r["time_std_s"], r["time_n"])
        lines.append(f"| {r['method']} | {scores} | {time_cell} | {cons} |")
    lines += ratio_section(results)
    lines += matched_section(results)
    lines += [
        "",
        "Coverage upper bound from the visible points: "
        f"{number(results['coverage_upper_bound'], 4, why_undefined(results, 'coverage_at_0.5'))}.",
        "",
        "![precision-recall](precision_recall.png) ![success-coverage](success_coverage.png)",
        "",
        "![inference time](inference_time.png)",
        "",
        "Time per frame covers raw points to selected grasps (voxelization, kernel maps, network, decoding and the "
        "streaming API's selection; for CGN its resampling, not its own FPS selection; the nn-spread entry adds "
        "the separately timed spreading of CGN's confidences to every point), mean ± std over the frames after "
        f"{cfg['warmup']} warm-up frames, in one process on this machine"
        + threads_clause(results.get("provenance", {}))
        + (f" (1-minute load average {results['provenance']['load_average']:.1f} at the end of the run: with other "
           "processes running, these times are not representative; `benchmarks/` measures speed on an idle machine)"
           if results.get("provenance", {}).get("load_average", 0) > 1.0 else "")
        + ("." if min_timed(results) >= MIN_TIMED_FRAMES else f"; fewer than {MIN_TIMED_FRAMES} timed frames are "
           "flagged as too few to trust.")
        + resumed_clause(results.get("provenance", {})),
    ]
    lines += physics_section(results)
    lines += calibration_section(results)
    lines += width_section(results)
    prov = results.get("provenance")
    if prov:
        lines += [
            "",
            "## Reproduce",
            "",
            f"`{prov['command']}`",
            "",
            f"Test data `{prov['data']}` (content SHA-256 of meta.json and shards, `eval.provenance.hash_dataset`: "
            f"`{prov['data_sha256']}`), seed {prov['seed']}, "
            f"{prov['scenes']} scenes. Without `--data`, `tsgrasp evaluate` generates the test set from the seed.",
        ]
        if prov.get("generate_command"):
            from ..data.resume import FORMAT

            fmt = prov.get("data_format", FORMAT)
            differs = (f"; this tsgrasp writes format {FORMAT}, whose scenes differ for the same seed, so regenerating "
                       "the same bytes needs a version that writes format " + str(fmt)) if fmt != FORMAT else ""
            lines += ["", f"The test data were made by `{prov['generate_command']}` (generator format {fmt}{differs})."]
        lines += versions_lines(prov)
    if (out / "clutter.md").exists():
        lines += ["", "Clutter removal in physics: [clutter.md](clutter.md)."]
    if "consistency" in results:
        lines += [
            "",
            "## Sensor consistency (Table I)",
            "",
            "Each scene rendered twice — structured-light model vs noisy underwater-stereo model "
            "(`tsgrasp.data.sensors`) — grasp contact positions binned into "
            f"{cfg['consistency']['cell']} m world cells, mean confidence per cell, RMSE between the sensors. "
            "A cell seen by one sensor only counts with confidence 0 for the other (column 'all cells'); "
            "'shared cells' uses cells both sensors produced.",
            "",
            "| method | RMSE (all cells) | RMSE (shared) | cells | shared cells |",
            "|---|---|---|---|---|",
        ]
        for name, c in results["consistency"].items():
            rmse = " | ".join(number(c[k], 4, why_undefined(results, "consistency")) for k in ("rmse", "rmse_shared"))
            lines.append(f"| {name} | {rmse} | {c['cells']} | {c['shared_cells']} |")
    path = out / "report.md"
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def resumed_clause(prov: dict) -> str:
    """Say so when part of the run was read back from an interrupted one (``eval/resume.py``)."""
    if not prov.get("resumed_frames"):
        return ""
    return (f" {prov['resumed_frames']} of the {prov['scenes']} frames were scored by an earlier, interrupted run "
            "with the same settings and read back (their times are that run's; every score is what an "
            "uninterrupted run gives).")


def min_timed(results: dict) -> int:
    return min((m.get("time_n") or 0 for m in results["methods"].values()), default=0)


def plot_clutter(results: dict, path: Path) -> Path:
    names = list(results["clutter"])
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(6, 4))
    sr = [100 * results["clutter"][n]["success_rate"] for n in names]
    dr = [results["clutter"][n]["percent_cleared"] for n in names]
    ax.bar(x - 0.2, sr, 0.4, label="grasp success rate (%)", color="tab:blue")
    ax.bar(x + 0.2, dr, 0.4, label="objects cleared (%)", color="tab:orange")
    ax.set_xticks(x, names)
    ax.set(ylim=(0, 100), ylabel="%", title="Clutter removal in MuJoCo")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)


def write_clutter_report(results: dict, out: Path) -> Path:
    """``clutter.md``, ``clutter.png`` and ``clutter.json`` under ``out``; returns the Markdown path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plot_clutter(results, out / "clutter.png")
    write_text_atomic(out / "clutter.json", json.dumps(results, indent=1))
    c, prov = results["config"]["clutter"], results["provenance"]
    lines = [
        "# Clutter removal in physics",
        "",
        f"VGN's protocol in MuJoCo (`tsgrasp.eval.clutter`): {c['scenes']} {c['scene_type']} scenes of "
        f"{c['objects_range'][0]}–{c['objects_range'][1]} held-out objects; observe along a {c['frames']}-view "
        "orbit (TSGrasp-4 uses the window, the others the newest view), execute the most confident selected grasp, "
        f"remove the object if it was lifted, re-observe; stop when clear, after {c['max_failures']} failures in a "
        f"row or {c['max_attempts']} attempts. Same scenes and orbits for every method. Fingers open: "
        f"{results['config'].get('physics', {}).get('opening', 'max')}"
        + checks_note(results["config"].get("physics", {})) + ".",
        "",
        "| method | grasp success rate | objects cleared | attempts | objects | failed attempts by outcome |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results["clutter"].items():
        failed = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in r.get("outcomes", {}).items() if k != "held")
        lines.append(f"| {name} | {100 * r['success_rate']:.1f} % | {r['percent_cleared']:.1f} % | {r['attempts']} | "
                     f"{r['objects']} | {failed or ('none' if 'outcomes' in r else 'not recorded')} |")
    lines += confidence_table(results["clutter"])
    lines += ["", "![clutter removal](clutter.png)", "", "## Reproduce", "", f"`{prov['command']}`", "",
              f"Objects from `{prov['data']}` (SHA-256 `{prov['data_sha256']}`), seeds {prov['seed']} / "
              f"{prov['clutter_seed']}."]
    path = out / "clutter.md"
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def plot_reliability(results: dict, path: Path) -> Path:
    """Reliability diagram: positive rate against mean confidence per confidence bin, with each ECE."""
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    ax.plot([0, 1], [0, 1], color="gray", ls=":", label="calibrated")
    for name, m in results["methods"].items():
        c = np.asarray(m["reliability"], dtype=float)
        used = c[:, 0] > 0
        ax.plot(c[used, 1] / c[used, 0], c[used, 2] / c[used, 0], marker="o", color=COLORS.get(name),
                label=f"{name} (ECE {number(m['ece'], 3, 'no points')})")
    ax.set(xlabel="mean confidence in bin", ylabel="share of positive points", xlim=(0, 1), ylim=(0, 1),
           title="Reliability (10 confidence bins)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def versions_lines(prov: dict) -> list[str]:
    """The packages of this run and of the data set's generation (``tsgrasp.versions``): one seed makes the same
    bytes only under the same packages."""
    if "versions" not in prov:
        return []
    def listing(v: dict) -> str:
        return ", ".join(f"{k} {v[k]}" for k in sorted(v))

    made = prov.get("data_made_with")
    data = (" The data set records none (made before tsgrasp recorded them)." if made is None
            else " The same as made the data set." if made == prov["versions"]
            else f" The data set was made with: {listing(made)}.")
    return ["", f"Packages of this run: {listing(prov['versions'])}.{data}"]


def summary_table(results: dict) -> tuple[list[str], list[list[str]]]:
    """Column names and rows of the summary ``tsgrasp evaluate`` prints: AP, time, consistency and physics."""
    ks = [k for k in next(iter(summary_rows(results)), {}) if k.startswith("physics_")]
    columns = ["method", "AP", "time (s)", "consistency RMSE", *[k.removeprefix("physics_") for k in ks]]
    rows = []
    for r in summary_rows(results):
        rmse = (number(r["consistency_rmse"], 4, why_undefined(results, "consistency"))
                if "consistency_rmse" in r else "-")
        phys = [number(r[k], 3, why_undefined(results, "physics")) if k in r else "-" for k in ks]
        rows.append([r["method"], number(r["ap"], 4, why_undefined(results, "ap")),
                     timing(r["time_mean_s"], r["time_std_s"], r["time_n"]), rmse, *phys])
    return columns, rows
