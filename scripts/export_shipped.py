"""Export the three CPU training runs to src/tsgrasp/weights with a model card each.

    python scripts/export_shipped.py [--runs runs] [--data data/train]
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

from tsgrasp.data.dataset import GraspDataset
from tsgrasp.model.pretrained import export_pretrained
from tsgrasp.train.checkpoint import latest_checkpoint

RUNS = {"tsgrasp-4": "tsgrasp-4-cpu", "tsgrasp-1": "tsgrasp-1-cpu", "contact-graspnet": "cgn-cpu"}


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def card(name: str, preset: str, run_cfg: dict, extra: dict, data_meta: dict, n_train: int, n_val: int) -> str:
    p = run_cfg["preset"]
    d = data_meta["config"]
    return f"""# {name}

Preset `{preset}`, trained with `tsgrasp train --preset {preset}` (see `scripts/train_shipped.sh`).

| | |
|---|---|
| data | `tsgrasp generate` seed {d['seed']}: {d['scenes']} scenes x {d['trajectories_per_scene']} trajectories x \
{d['frames']} frames, {d['render']['width']}x{d['render']['height']} px, {d['render']['fov_y_deg']} deg fov, \
{d['library']['n_objects']} procedural objects |
| training examples | {n_train} ({p['data']['frames']}-frame windows, {p['data']['points_per_frame']} points/frame, \
workspace crop {p['data']['workspace']}) |
| validation examples | {min(n_val, run_cfg['train']['val_examples'])} of {n_val} (held-out objects) |
| steps / epochs | {extra.get('steps')} / {extra.get('epochs')} (batch {p['batch_size']}, Adam lr {p['lr']}, decay \
{p['lr_decay']} per epoch) |
| wall time | {extra.get('wall_s', 0) / 60:.1f} min |
| hardware | {cpu_name()}, 1 thread per run, three runs side by side on a 2-core machine |
| validation loss | {extra.get('val_total', float('nan')):.4f} (BCE {extra.get('val_bce', float('nan')):.4f}, \
ADD-S {extra.get('val_adds', float('nan')):.4f}, width {extra.get('val_width', float('nan')):.4f}) |
| validation AP (point level) | {extra.get('val_ap', float('nan')):.4f} |

Numbers are measured by the run itself (final validation at its last step). Validation AP is over the
points the model predicts at: every point for TSGrasp, the FPS prediction points for Contact-GraspNet, so
it does not compare methods; `tsgrasp evaluate` scores all of them on the same points. Other jobs (tests,
a benchmark) shared the machine for part of the run. Weights are stored in fp16 and loaded as fp32 by
`tsgrasp.load_pretrained("{name}")`.
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--data", type=Path, default=Path("data/train"))
    args = ap.parse_args()
    data_meta = json.loads((args.data / "meta.json").read_text())
    for name, preset in RUNS.items():
        run = args.runs / preset
        if latest_checkpoint(run) is None:
            print(f"skip {name}: no checkpoint in {run}")
            continue
        run_cfg = json.loads((run / "config.json").read_text())
        ckpt = latest_checkpoint(run)
        extra = json.loads((run / "checkpoints" / f"{ckpt}.json").read_text())["extra"]
        from tsgrasp.data.dataset import DatasetConfig
        from tsgrasp.model.pretrained import config_from_dict

        dcfg = config_from_dict(DatasetConfig, run_cfg["preset"]["data"])
        n_train = len(GraspDataset(args.data, "train", dcfg))
        n_val = len(GraspDataset(args.data, "val", dcfg))
        text = card(name, preset, run_cfg, extra, data_meta, n_train, n_val)
        record = {"training": extra, "n_train_examples": n_train, "data_seed": data_meta["config"]["seed"]}
        print("exported", export_pretrained(run, name, text, record))


if __name__ == "__main__":
    main()
