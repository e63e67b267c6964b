"""Point AP of model records on the train / val / test examples of data sets (issue 13, reports/viewpoint:
did fine-tuning lower TSGrasp-1 everywhere, or only on the test set's few objects?).

    python scripts/split_ap_probe.py --train DATA/paper-train --test DATA/paper-test \
        --model tsgrasp-1 --model t1-paper-lr1e-4=runs/viewpoint-weights
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from tsgrasp.data.dataset import GraspDataset, collate
from tsgrasp.eval.metrics import average_precision
from tsgrasp.model.pretrained import load_pretrained
from tsgrasp.train.presets import get_preset


def split_ap(net: torch.nn.Module, ds: GraspDataset, picks: np.ndarray, batch: int = 8) -> float:
    confs, labels = [], []
    with torch.no_grad():
        for s in range(0, len(picks), batch):
            b = collate([ds[int(i)] for i in picks[s : s + batch]])
            conf = torch.sigmoid(net(b["points"])["logit"])
            confs.append(conf[b["point_valid"]].numpy())
            labels.append(b["labels"][b["point_valid"]].numpy())
    return average_precision(np.concatenate(confs), np.concatenate(labels))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", type=Path, required=True, help="a data set whose train and val splits are probed")
    ap.add_argument("--test", type=Path, required=True, help="a test-only data set")
    ap.add_argument("--model", action="append", required=True, metavar="NAME[=WEIGHTS_DIR]")
    ap.add_argument("--preset", default="tsgrasp-1-cpu", help="the preset whose examples are cut")
    ap.add_argument("--examples", type=int, default=48)
    args = ap.parse_args()
    data = get_preset(args.preset).data
    sets = {"train": GraspDataset(args.train, "train", data), "val": GraspDataset(args.train, "val", data),
            "test": GraspDataset(args.test, "test", data)}
    rng = np.random.default_rng(0)
    picks = {k: rng.choice(len(ds), min(args.examples, len(ds)), replace=False) for k, ds in sets.items()}
    print("| model | " + " | ".join(f"AP {k}" for k in sets) + " |")
    print("|---|" + "---|" * len(sets))
    for spec in args.model:
        name, _, wd = spec.partition("=")
        net = load_pretrained(name, weights_dir=Path(wd) if wd else None).eval()
        print(f"| {name} | " + " | ".join(f"{split_ap(net, ds, picks[k]):.3f}" for k, ds in sets.items()) + " |")


if __name__ == "__main__":
    main()
