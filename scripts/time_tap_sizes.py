"""How much an inflated 4-D TSGrasp net uses time: per 4-D submanifold layer, the RMS of its time taps (kernel
offsets reading another frame) over the RMS of its other taps, for each given model. An inflated net starts at 0.

    python scripts/time_tap_sizes.py tsgrasp-4 [NAME ...] [--weights-dir DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from tsgrasp.model.pretrained import load_pretrained
from tsgrasp.train.updates import time_taps


def tap_ratios(net: torch.nn.Module) -> dict[str, float]:
    """Layer name → time-tap RMS / other-tap RMS, for the layers whose time taps can read another frame."""
    names = {id(p): n.removesuffix(".weight") for n, p in net.named_parameters()}
    out = {}
    for w, rows in time_taps(net):
        others = torch.ones(w.shape[0], dtype=torch.bool)
        others[rows] = False
        t, c = w.detach()[rows], w.detach()[others]
        out[names[id(w)]] = float(t.pow(2).mean().sqrt() / c.pow(2).mean().sqrt())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+")
    ap.add_argument("--weights-dir", type=Path, action="append", default=[],
                    help="where to look for a model's name.json + name.safetensors (repeatable; then the shipped ones)")
    args = ap.parse_args()
    table = {}
    for name in args.models:
        dirs = [d for d in args.weights_dir if (d / f"{name}.json").exists()]
        table[name] = tap_ratios(load_pretrained(name, weights_dir=dirs[0] if dirs else None))
    layers = [k for k in next(iter(table.values())) if any(r[k] > 0 for r in table.values() if k in r)]
    print("| layer | " + " | ".join(table) + " |\n|---|" + "---|" * len(table))
    for k in layers:
        print(f"| {k} | " + " | ".join(f"{r.get(k, float('nan')):.4f}" for r in table.values()) + " |")


if __name__ == "__main__":
    main()
