"""Write a single-frame model's weights inflated into a 4-frame 4-D network (``model.inflate``: the same outputs on
4 identical frames) as a new model in a weights directory, with no further training: the control of
``reports/noisy-training`` (what the 4-frame window alone does to a model that never learned time).

    python scripts/inflate_weights.py --weights-dir runs/noisy-weights --source noisy-tsgrasp-1 \
        --like noisy-tsgrasp-4 --name inflated-noisy-tsgrasp-1
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import torch
from safetensors.torch import save_file

from tsgrasp.model.inflate import inflate
from tsgrasp.model.pretrained import load_pretrained


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights-dir", type=Path, required=True)
    ap.add_argument("--source", required=True, help="the single-frame model to inflate")
    ap.add_argument("--like", required=True, help="a 4-frame model of the same directory whose record (model and "
                    "data config) the new one copies")
    ap.add_argument("--name", required=True)
    args = ap.parse_args()
    wd = args.weights_dir
    net4 = inflate(load_pretrained(args.source, weights_dir=wd))
    source = json.loads((wd / f"{args.source}.json").read_text())
    record = json.loads((wd / f"{args.like}.json").read_text())
    record.update(name=args.name, calibration=source["calibration"],
                  lineage=[*source["lineage"], {"stage": f"{args.source} inflated to 4 frames, no further training"}])
    save_file({k: v.contiguous() for k, v in net4.state_dict().items()}, str(wd / f"{args.name}.safetensors"))
    shutil.copy(wd / f"{args.source}.md", wd / f"{args.name}.md")
    (wd / f"{args.name}.json").write_text(json.dumps(record, indent=1))
    back = load_pretrained(args.name, weights_dir=wd)
    same = all(torch.equal(a, b) for a, b in zip(back.state_dict().values(), net4.state_dict().values(), strict=True))
    print(f"wrote {wd / args.name}.safetensors (reloads identically: {same})")


if __name__ == "__main__":
    main()
