"""Streaming latency per frame, stage by stage, for TSGrasp-1, TSGrasp-4 and Contact-GraspNet on the same clip.

Stages: points (back-projection, crop, cap), voxelize (voxels + point→voxel index), backbone (kernel-map
hashing + convolutions), heads (+ grasp decoding), selection (threshold, top-k, farthest-point spread); CGN
has one "model" stage. 45 000 points per frame, the shipped models (untrained presets if none are shipped).

    python benchmarks/stream.py [--frames 10] [--threads 2]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from tsgrasp.model.pretrained import available, load_pretrained
from tsgrasp.stream import DetectorConfig, GraspDetector
from tsgrasp.stream.run import DemoSceneConfig, demo_recording, stream_recording
from tsgrasp.train.presets import get_preset
from tsgrasp.train.tasks import build_task

MODELS = {"tsgrasp-1": "tsgrasp-1-cpu", "tsgrasp-4": "tsgrasp-4-cpu", "contact-graspnet": "cgn-cpu"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--points", type=int, default=45000)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rec, _ = demo_recording(DemoSceneConfig(frames=args.frames))
    print(f"torch {torch.__version__}, {args.threads} threads, {len(rec)} frames of "
          f"{rec.depth.shape[2]}x{rec.depth.shape[1]}, up to {args.points} points per frame; first 2 frames = warm-up")
    stages = ["points", "voxelize", "backbone", "heads", "model", "selection"]
    table = {}
    for name, preset in MODELS.items():
        model = load_pretrained(name) if name in available() else build_task(
            get_preset(preset).model, get_preset(preset).loss).net.eval()
        det = GraspDetector(model, DetectorConfig(max_points_per_frame=args.points))
        results = stream_recording(det, rec)[2:]
        table[name] = {s: float(np.median([r.timings.get(s, 0.0) for r in results])) for s in stages}
        table[name]["total"] = float(np.median([sum(r.timings.values()) for r in results]))
    cgn = table["contact-graspnet"]["total"]
    print("\nmedian ms per frame\n| stage | " + " | ".join(table) + " |\n|---|" + "---|" * len(table))
    for s in [*stages, "total"]:
        print(f"| {s} | " + " | ".join(f"{1000 * table[n][s]:.1f}" for n in table) + " |")
    print("| / CGN | " + " | ".join(f"{table[n]['total'] / cgn:.2f}" for n in table) + " |")
    t4 = table["tsgrasp-4"]
    share = (t4["voxelize"] + t4["backbone"]) / t4["total"]
    print(f"\nTSGrasp-4: voxelize + backbone (incl. hashing) = {100 * share:.0f}% of the frame")


if __name__ == "__main__":
    main()
