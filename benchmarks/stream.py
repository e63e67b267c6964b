"""Streaming latency per frame, stage by stage, for TSGrasp-1, TSGrasp-4 and Contact-GraspNet on the same clip.

Stages: points (back-projection, crop, cap), voxelize (voxels + point→voxel index), backbone (kernel-map
hashing + convolutions), heads (+ grasp decoding), selection (threshold, top-k, farthest-point spread); CGN
has one "model" stage. 45 000 points per frame, the shipped models (untrained presets if none are shipped).
Then the 4-frame window computed in full vs with the decoder restricted to what the newest frame's outputs
read (``SparseUNet.forward_rows``), on the same windows, for the shipped and the paper-width network.

    python benchmarks/stream.py [--frames 10] [--threads 2]
"""

from __future__ import annotations

import argparse
import time
from collections import deque

import numpy as np
import torch

from tsgrasp.model.net import predict_newest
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
    window_gain(rec, args.points)


def window_gain(rec, points: int) -> None:
    """The whole 4-frame window recomputed (full decoder) vs the decoder restricted to the newest frame, on
    the same windows, alternating; for the shipped CPU model and the paper-width network (random weights)."""
    nets = {"tsgrasp-4 (shipped)": load_pretrained("tsgrasp-4") if "tsgrasp-4" in available() else None,
            "tsgrasp-4-paper (untrained)": build_task(get_preset("tsgrasp-4-paper").model,
                                                      get_preset("tsgrasp-4-paper").loss).net.eval()}
    cheap = load_pretrained("tsgrasp-1") if "tsgrasp-1" in available() else nets["tsgrasp-4-paper (untrained)"]
    det = GraspDetector(cheap, DetectorConfig(max_points_per_frame=points))
    det.window = deque(maxlen=4)  # the windows a 4-frame model would see
    windows = []
    for i in range(min(len(rec), 7)):
        det.push(rec.depth[i], rec.K, rec.T_world_cams[i], float(rec.stamps[i]))
        if len(det.window) == 4:
            windows.append(det.window_in_newest_frame())
    print(f"\nfull window vs newest-frame decoder (predict_newest, median s over {len(windows)} windows)")
    print("| model | full | newest-frame decoder | ratio | max |conf diff| |\n|---|---|---|---|---|")
    for name, net in nets.items():
        if net is None:
            continue
        full, rows, diff = [], [], 0.0
        for frames in windows:
            t = time.perf_counter()
            ref = predict_newest(net, frames, restrict=False)[2]
            t1 = time.perf_counter()
            conf = predict_newest(net, frames, restrict=True)[2]
            full.append(t1 - t)
            rows.append(time.perf_counter() - t1)
            diff = max(diff, float((conf - ref).abs().max()))
        f, r = float(np.median(full)), float(np.median(rows))
        print(f"| {name} | {f:.3f} | {r:.3f} | {r / f:.2f} | {diff:.1e} |")


if __name__ == "__main__":
    main()
