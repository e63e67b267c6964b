"""Whether the fitted table check ranks as the known table height does, frame by frame: the top grasp and the
whole ranking of each method under both selections (``physics.physics_ranking`` with ``fit_table`` and with
``table_check``), on a test set's first N frames.

    python scripts/support_rankings.py --data /work/data/large-test --scenes 400 \
        --methods shipped-tsgrasp-1,shipped-tsgrasp-4,clean6-contact-graspnet --weights-dir runs/clean6-weights
"""

from __future__ import annotations

import argparse

import torch

from tsgrasp.data.dataset import poses_of
from tsgrasp.eval.evaluate import EvaluateConfig, dataset_for, load_methods
from tsgrasp.eval.physics import PhysicsEvalConfig, physics_ranking
from tsgrasp.eval.scoring import scene_of, window_of
from tsgrasp.model.pretrained import load_pretrained


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--scenes", type=int, default=400)
    ap.add_argument("--methods", default="tsgrasp-4,tsgrasp-1,contact-graspnet")
    ap.add_argument("--weights-dir", default=None)
    args = ap.parse_args()
    cfg = EvaluateConfig(data=args.data, scenes=args.scenes)
    ds = dataset_for(cfg)
    rankings = {"fitted": physics_ranking(PhysicsEvalConfig()),
                "known": physics_ranking(PhysicsEvalConfig(table_check=True))}
    methods = load_methods(tuple(args.methods.split(",")), lambda n: load_pretrained(n, weights_dir=args.weights_dir))
    top = {m.name: 0 for m in methods}
    whole = {m.name: 0 for m in methods}
    n = min(args.scenes, len(ds))
    for i in range(n):
        ex = ds[i]
        window, T, poses = window_of(ex), scene_of(ds, i)["T_world_latest"], poses_of(ex)
        for m in methods:
            a, b = (m.predict(window, torch.Generator().manual_seed(cfg.seed + i), poses, r, T).selected
                    for r in rankings.values())
            top[m.name] += int(len(a) > 0 and len(b) > 0 and int(a[0]) == int(b[0]))
            whole[m.name] += int(torch.equal(a, b))
    print("| method | frames | same top grasp | same whole ranking |\n|---|---|---|---|")
    for name in top:
        print(f"| {name} | {n} | {top[name]} | {whole[name]} |")


if __name__ == "__main__":
    main()
