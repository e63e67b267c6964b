"""Export training runs to src/tsgrasp/weights with a model card each, a confidence temperature fitted on
the validation split and, when given, the held-out test numbers of a `tsgrasp evaluate` report.

    python scripts/export_shipped.py --data DIR [--run tsgrasp-4=runs/t4-inflated ...] [--report reports/cpu-models]
    python scripts/export_shipped.py --data DIR --add-views tsgrasp-1,tsgrasp-4   # records exported before views
    python scripts/export_shipped.py --drop-time-taps tsgrasp-4 [--report DIR ...]  # see drop_time_taps()

A run started from a shipped model (`tsgrasp train --init-from`) records that model's lineage in
`init_record.json`; the card lists every stage and the total training budget.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

from tsgrasp.atomic import atomic_path
from tsgrasp.data.dataset import VIEW_QUANTILES, DatasetConfig, GraspDataset, median_range, newest_frame_spans
from tsgrasp.eval.calibration import calibrate
from tsgrasp.eval.methods import Method
from tsgrasp.geometry import angular_spacing
from tsgrasp.model.pretrained import WEIGHTS_DIR, config_from_dict, export_pretrained, load_pretrained
from tsgrasp.train.checkpoint import latest_checkpoint

MADE_BY = "`scripts/train_shipped.sh` makes all three"
VIEW_EXAMPLES = 64
"""Training examples whose newest frames measure a model's training views (a record's ``views``)."""
RUNS = {"tsgrasp-4": "runs/tsgrasp-4-cpu", "tsgrasp-1": "runs/tsgrasp-1-cpu", "contact-graspnet": "runs/cgn-cpu"}


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def loss_text(loss: dict) -> str:
    """The loss weights of a preset record (``LossConfig``), as the card states them."""
    if not loss:
        return "the preset's"
    hard = loss.get("bce_top_fraction", 1.0)
    kept = f" (hardest {hard:.0%} of terms)" if hard < 1 else ""
    return f"BCE {loss.get('bce_weight')}{kept} + ADD-S {loss.get('adds_weight')} + width {loss.get('width_weight')}"


def stage_rows(lineage: list[dict], preset: str, run_cfg: dict, extra: dict) -> tuple[list[str], float]:
    """One table row per training stage and the total wall time in minutes."""
    stages = [*lineage, {"name": "this run", "preset": preset, "training": extra,
                         "lr": run_cfg["preset"]["lr"], "init_from": lineage[-1]["name"] if lineage else None}]
    rows, total = [], 0.0
    for i, s in enumerate(stages, 1):
        t = s.get("training", {})
        total += t.get("wall_s", 0) / 60
        start = f"from `{stages[i - 2]['name']}`" if i > 1 else "from scratch"
        rows.append(f"| stage {i} | `{s.get('preset')}` {start}: {t.get('steps')} steps, "
                    f"{t.get('wall_s', 0) / 60:.1f} min |")
    return rows, total


def report_labels(reports: list[Path]) -> dict[Path, str]:
    """Each report's shortest trailing path that no other report shares (``many/clean`` beside ``large/clean``)."""
    for depth in range(1, max((len(r.parts) for r in reports), default=1) + 1):
        labels = {r: "/".join(r.parts[-depth:]) for r in reports}
        if len(set(labels.values())) == len(reports):
            return labels
    return {r: str(r) for r in reports}


def test_rows(reports: list[Path], method: str) -> list[str]:
    """The card's test rows for ``method`` from each evaluate report that scored it (labelled by report
    when there are several, e.g. clean and noisy test depth)."""
    rows, labels = [], report_labels(reports)
    for report in reports:
        if not (report / "metrics.json").exists():
            continue
        m = json.loads((report / "metrics.json").read_text())["methods"].get(method)
        if m is None:
            continue
        at = f" ({labels[report]})" if len(reports) > 1 else ""
        ph = m.get("physics", {})
        w = m.get("width", {})
        rows += [f"| test AP (`tsgrasp evaluate`, {report}) | {m['ap']:.3f} |", f"| test ECE{at} | {m['ece']:.4f} |"]
        ks = [k for k in ph if k.startswith("success@")]
        if ks:
            rows.append(f"| physics {' / '.join(ks)}{at} | {' / '.join(f'{ph[k]:.2f}' for k in ks)} |")
        if w.get("n"):
            rows.append(f"| width: median abs. error, share narrower than the object{at} | "
                        f"{w['median_abs_error_mm']:.1f} mm, {w['narrower_share']:.3f} |")
    return rows


def card(name: str, preset: str, run_cfg: dict, extra: dict, data_meta: dict, n_train: int, n_val: int,
         lineage: list[dict], calibration: dict, reports: list[Path], made_by: str = MADE_BY,
         report_method: str | None = None) -> str:
    p = run_cfg["preset"]
    d = data_meta["config"]
    stages, total = stage_rows(lineage, preset, run_cfg, extra)
    lib = d["library"]
    return f"""# {name}

Preset `{preset}` (`tsgrasp train --preset {preset}{' --init-from ' + lineage[-1]['name'] if lineage else ''}`;
{made_by}).

| | |
|---|---|
| data | `tsgrasp generate` seed {d['seed']}: {d['scenes']} scenes x {d['trajectories_per_scene']} trajectories x \
{d['frames']} frames, {d['render']['width']}x{d['render']['height']} px, {d['render']['fov_y_deg']} deg fov, \
{lib['n_objects']} procedural objects |
| training examples | {n_train} ({p['data']['frames']}-frame windows, {p['data']['points_per_frame']} points/frame, \
workspace crop {p['data']['workspace']}, sensor augmentation {p['data'].get('sensor', 'none')}) |
| validation examples | {min(n_val, run_cfg['train']['val_examples'])} of {n_val} (held-out objects) |
{chr(10).join(stages)}
| total training budget | {total:.1f} min wall time |
| this stage | {extra.get('steps')} steps / {extra.get('epochs')} epochs, batch {p['batch_size']}, Adam lr {p['lr']}, \
decay {p['lr_decay']} per epoch; loss {loss_text(p.get('loss', {}))} |
| hardware | {cpu_name()}, 1 thread per run, runs side by side on a 2-core machine |
| validation loss | {extra.get('val_total', float('nan')):.4f} (BCE {extra.get('val_bce', float('nan')):.4f}, \
ADD-S {extra.get('val_adds', float('nan')):.4f}, width {extra.get('val_width', float('nan')):.4f}) |
| validation AP (point level) | {extra.get('val_ap', float('nan')):.4f} |
| confidence temperature | {calibration['temperature']:.3f} (fitted on {calibration['fitted_on']}; validation ECE \
{calibration['ece_before']:.4f} → {calibration['ece_after']:.4f}) |
{chr(10).join(test_rows(reports, report_method or name))}

Numbers above the temperature are measured by the run itself (final validation at its last step);
validation AP is over the points the model predicts at (every point for TSGrasp, the FPS prediction
points for Contact-GraspNet), so it does not compare methods: `tsgrasp evaluate` scores them all on the
same points. Other jobs shared the machine for part of each run. Weights are stored in fp16 and loaded
as fp32 by `tsgrasp.load_pretrained("{name}")`, which divides the confidence logits by the temperature.
"""


def carried_sections(previous_card: str) -> str:
    """The hand-written ``## `` sections of a card (e.g. evaluations added after the export), which a
    re-export of the same weights (``--reuse-calibration``) keeps: the generated card has no ``## `` heading,
    so they start at the first one."""
    lines = previous_card.splitlines(keepends=True)
    start = next((i for i, line in enumerate(lines) if line.startswith("## ")), None)
    return "" if start is None else "\n" + "".join(lines[start:])


def export_one(name: str, run: Path, data: Path, data_meta: dict, reports: list[Path], val_examples: int,
               weights_dir: Path, reuse_calibration: bool = False, made_by: str = MADE_BY,
               report_method: str | None = None) -> Path:
    run_cfg = json.loads((run / "config.json").read_text())
    card_path = weights_dir / f"{name}.md"
    previous_card = card_path.read_text() if card_path.exists() else ""  # read before the weights overwrite it
    ckpt = latest_checkpoint(run)
    extra = json.loads((run / "checkpoints" / f"{ckpt}.json").read_text())["extra"]
    init = run / "init_record.json"
    lineage = json.loads(init.read_text())["lineage"] if init.exists() else []
    dcfg = config_from_dict(DatasetConfig, run_cfg["preset"]["data"])
    train = GraspDataset(data, "train", dcfg)
    n_train = len(train)
    n_val = len(GraspDataset(data, "val", dcfg))  # the run validated on its own windows
    # a model trained for one named camera (e.g. wrist-fingers) is calibrated on what that camera sees; the
    # noisy-sensor mix (random) on clean frames, as before
    sensor = dcfg.sensor if dcfg.sensor != "random" else "none"
    val = GraspDataset(data, "val", DatasetConfig(frames=4, points_per_frame=dcfg.points_per_frame,
                                                  workspace=dcfg.workspace, seed=1, sensor=sensor))
    record = {"training": extra, "n_train_examples": n_train, "data_seed": data_meta["config"]["seed"],
              "lineage": lineage, "calibration": {"temperature": 1.0}, "views": measure_views(train)}
    previous = weights_dir / f"{name}.json"
    if reuse_calibration and previous.exists() and "calibration" in json.loads(previous.read_text()):
        record["calibration"] = json.loads(previous.read_text())["calibration"]  # same run, same weights
    else:
        export_pretrained(run, name, "", record, weights_dir)  # weights first: the temperature is fitted on them
        method = Method(name, load_pretrained(name, weights_dir=weights_dir))
        record["calibration"] = calibrate(method, val, val_examples)
    text = card(name, run_cfg["preset"]["name"], run_cfg, extra, data_meta, n_train, n_val, lineage,
                record["calibration"], reports, made_by, report_method)
    text = text.rstrip("\n") + "\n\n" + views_line(record["views"], run_cfg["preset"]["data"])
    if reuse_calibration:  # the same weights again: what was evaluated on them since still holds
        text += carried_sections(previous_card)
    return export_pretrained(run, name, text, record, weights_dir)


def measure_views(train: GraspDataset) -> dict:
    """A record's ``views``: the spans of median point ranges and of angular point spacings of the training
    frames (the streaming detector warns when a camera's frames lie outside the first or well above the second)."""
    # one pass over the examples for both spans (each example is read and sampled again)
    (lo, hi), (s_lo, s_hi) = newest_frame_spans(train, VIEW_EXAMPLES, VIEW_QUANTILES, "views", median_range,
                                                angular_spacing)
    return {"median_range_m": [round(lo, 3), round(hi, 3)], "angular_spacing_rad": [round(s_lo, 6), round(s_hi, 6)],
            "examples": VIEW_EXAMPLES, "data": train.root.name}


def views_line(views: dict, data_config: dict) -> str:
    """The card's paragraph on the training views and density (generated text: no ``## `` heading, see
    carried_sections)."""
    lo, hi = views["median_range_m"]
    box = data_config.get("workspace")
    inside = "" if box is None else f" inside the workspace box {tuple(round(v, 3) for v in box)} m"
    return (f"Training views: the newest frames of {views['examples']} training examples (`{views['data']}`) "
            f"have median point ranges {lo:.2f}-{hi:.2f} m (2nd-98th percentile); a stream whose frames lie "
            "well outside this span is warned once (`stream.checks.range_warning`). Training frames held "
            f"{data_config['points_per_frame']} points each{inside}{spacing_clause(views)}: on sparser frames a "
            "model loses AP fast "
            "(`reports/density/`: at 3 000 points the clean TSGrasp-1 trained at 12 000 lost a third of its AP, "
            "TSGrasp-4 a fifth, Contact-GraspNet a tenth).\n")


def spacing_clause(views: dict) -> str:
    """The card's words on the training frames' point spacing, where the record has it."""
    span = views.get("angular_spacing_rad")
    if span is None:
        return ""
    return (f", {span[0] * 1e3:.1f}-{span[1] * 1e3:.1f} mrad apart (`geometry.angular_spacing`; a stream whose first "
            "frame's points lie over 1.2x the top of that span apart is warned, `stream.checks.sparse_warning`)")


def add_views(name: str, data: Path, weights_dir: Path) -> Path:
    """Measure and add ``views`` to an exported record (and its card) without touching its weights."""
    path = weights_dir / f"{name}.json"
    record = json.loads(path.read_text())
    record["views"] = measure_views(GraspDataset(data, "train", config_from_dict(DatasetConfig, record["data_config"])))
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(record, indent=2))
    card_path = path.with_suffix(".md")
    lines = [line for line in card_path.read_text().splitlines(keepends=True)
             if not line.startswith("Training views: ")]
    heading = next((i for i, line in enumerate(lines) if line.startswith("## ")), len(lines))
    end = heading
    while end > 0 and lines[end - 1].strip() == "":  # the paragraph goes after the generated text's last one
        end -= 1
    # the blank lines it stands between are replaced too, so that a second run leaves the same card
    after = ["\n"] if heading < len(lines) else []
    lines[end:heading] = ["\n", views_line(record["views"], record["data_config"]), *after]
    with atomic_path(card_path) as tmp:
        tmp.write_text("".join(lines))
    return path


TEST_ROW_PREFIXES = ("| test AP", "| test ECE", "| physics success", "| width: median")


def drop_time_taps(name: str, weights_dir: Path, out_dir: Path, reports: list[Path], report_method: str | None,
                   note: str) -> Path:
    """Write ``name`` from ``weights_dir`` to ``out_dir`` without its time taps (``model.inflate.without_time_taps``):
    the same training record, temperature and lineage, ``model_config.unet.time_taps = false`` and a
    ``derived`` entry; the card keeps its training rows, takes its test rows from ``reports`` (scored as
    ``report_method``) and starts its hand-written sections with ``note``."""
    from tsgrasp.model.inflate import without_time_taps
    from tsgrasp.model.pretrained import write_record

    record = json.loads((weights_dir / f"{name}.json").read_text())
    if not record["model_config"]["unet"].get("time_taps", True):
        raise ValueError(f"{name}: its record already has no time taps")
    net = without_time_taps(load_pretrained(name, weights_dir=weights_dir))
    record["model_config"]["unet"]["time_taps"] = False
    record["derived"] = {"from": f"{name} with time taps", "change": "without_time_taps", "note": note}
    lines = (weights_dir / f"{name}.md").read_text().splitlines()
    heading = next((i for i, line in enumerate(lines) if line.startswith("## ")), len(lines))
    generated, handwritten = lines[:heading], lines[heading:]
    rows = [i for i, line in enumerate(generated) if line.startswith(TEST_ROW_PREFIXES)]
    at = rows[0] if rows else max(i for i, line in enumerate(generated) if line.startswith("| "))
    generated = [line for line in generated if not line.startswith(TEST_ROW_PREFIXES)]
    generated[at:at] = test_rows(reports, report_method or name)
    text = "\n".join(generated).rstrip("\n") + "\n\n## Time taps dropped\n\n" + note.strip() + "\n"
    if handwritten:
        text += "\n" + "\n".join(handwritten).replace("this model", "this model with time taps") + "\n"
    return write_record(name, net.state_dict(), record, text, out_dir)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/train"))
    ap.add_argument("--run", action="append", default=[], metavar="NAME=RUN_DIR",
                    help="a shipped name and the run that makes it (default: the runs of train_shipped.sh)")
    ap.add_argument("--report", type=Path, action="append", default=[],
                    help="an evaluate report whose test numbers go in the cards (repeatable)")
    ap.add_argument("--report-method", action="append", default=[], metavar="NAME=METHOD",
                    help="the method a shipped name was scored as in the reports (default: the name itself)")
    ap.add_argument("--val-examples", type=int, default=48)
    ap.add_argument("--weights-dir", type=Path, default=WEIGHTS_DIR)
    ap.add_argument("--reuse-calibration", action="store_true",
                    help="keep the temperature already in the exported record and the card's hand-written "
                         "'## ' sections (re-exporting a card of the same weights)")
    ap.add_argument("--made-by", default=MADE_BY, help="the card's line on which script made the weights")
    ap.add_argument("--add-views", default=None, metavar="NAME,...",
                    help="only measure the training views of these exported records on --data and add them")
    ap.add_argument("--drop-time-taps", default=None, metavar="NAME,...",
                    help="only rewrite these exported records without their time taps (drop_time_taps)")
    ap.add_argument("--note", type=Path, default=None, help="with --drop-time-taps: a markdown file, the card's note")
    ap.add_argument("--out-dir", type=Path, default=None, help="with --drop-time-taps: where to write (default: "
                    "--weights-dir, in place)")
    args = ap.parse_args()
    scored_as = dict(r.split("=", 1) for r in args.report_method)
    if args.drop_time_taps:
        note = args.note.read_text() if args.note else "The time taps of its submanifold kernels are dropped."
        for name in args.drop_time_taps.split(","):
            print("written", drop_time_taps(name, args.weights_dir, args.out_dir or args.weights_dir, args.report,
                                            scored_as.get(name), note))
        return
    if args.add_views:
        for name in args.add_views.split(","):
            print("views added to", add_views(name, args.data, args.weights_dir))
        return
    runs = dict(r.split("=", 1) for r in args.run) if args.run else RUNS
    data_meta = json.loads((args.data / "meta.json").read_text())
    for name, run in runs.items():
        if latest_checkpoint(Path(run)) is None:
            print(f"skip {name}: no checkpoint in {run}")
            continue
        print("exported", export_one(name, Path(run), args.data, data_meta, args.report, args.val_examples,
                                     args.weights_dir, args.reuse_calibration, args.made_by, scored_as.get(name)))


if __name__ == "__main__":
    main()
