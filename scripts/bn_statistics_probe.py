"""Does re-estimating batch-norm statistics alone (no optimizer step) change a shipped model? (issue 13,
reports/viewpoint). Runs the model in train mode, without gradients, over training batches, then writes it as a
model record that `tsgrasp evaluate --weights-dir` reads.

    python scripts/bn_statistics_probe.py --data DATA/paper-train --out runs/bn-weights
    tsgrasp evaluate --data DATA/paper-test --weights-dir runs/bn-weights --methods tsgrasp-1-bn-only ...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from tsgrasp.data.dataset import GraspDataset, collate
from tsgrasp.model.pretrained import WEIGHTS_DIR, load_pretrained, write_record
from tsgrasp.train.presets import get_preset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--model", default="tsgrasp-1")
    ap.add_argument("--preset", default="tsgrasp-1-cpu", help="the preset whose data and batch size are used")
    ap.add_argument("--batches", type=int, default=50)
    args = ap.parse_args()
    preset = get_preset(args.preset)
    ds = GraspDataset(args.data, "train", preset.data)
    net = load_pretrained(args.model).train()
    order = torch.randperm(len(ds), generator=torch.Generator().manual_seed(0)).tolist()
    b = preset.batch_size
    with torch.no_grad():
        for s in range(args.batches):
            net(collate([ds[i] for i in order[s * b : (s + 1) * b]])["points"])
    name = f"{args.model}-bn-only"
    meta = {**json.loads((WEIGHTS_DIR / f"{args.model}.json").read_text()), "name": name}
    card = f"# {name}\n\n{args.model}, batch-norm statistics re-estimated on {args.batches} batches of {args.data}\n"
    print("wrote", write_record(name, net.eval().state_dict(), meta, card, args.out))


if __name__ == "__main__":
    main()
