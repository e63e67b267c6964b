#!/usr/bin/env bash
# Issue 13, reports/viewpoint: does the 4-frame model gain when its frames show the scene from different
# directions? The paper's orbits (Eqs. 7-9) step the azimuth by N(0, 1 deg) per frame, so a 4-frame window
# spans ~3 deg and adds little a single frame does not show. Here the same scenes are rendered along those
# orbits and along orbits with a 10-deg step, and TSGrasp-1, inflated TSGrasp-4 and coarse-fusion TSGrasp-4
# are fine-tuned from the shipped TSGrasp-1 on each, Contact-GraspNet from the shipped Contact-GraspNet, all
# for the same number of steps (one thread each, all eight side by side), then evaluated on held-out scenes of
# both kinds.
# Contact-GraspNet's step costs ~1.4x a TSGrasp-4 step on this machine (benchmarks/stream.py: 2.00 vs 1.47 s),
# so it gets 0.7x the steps: about the same training wall time.
#   bash scripts/viewpoint.sh [DATA_ROOT] [STEPS] [CGN_STEPS]
set -euo pipefail
root=${1:-data/viewpoint}
steps=${2:-500}
cgn_steps=${3:-350}
export OMP_NUM_THREADS=1
gen=(--frames 4 --workers 2)
test_gen=(--scenes 100 --trajectories-per-scene 1 --split-fractions 0 0 1 --seed 11)
[ -d "$root/wide-train/shards" ] || tsgrasp generate "${gen[@]}" --out "$root/wide-train" --scenes 1000 --seed 3 --orbit.yaw-step-std-deg 10
[ -d "$root/paper-train/shards" ] || tsgrasp generate "${gen[@]}" --out "$root/paper-train" --scenes 1000 --seed 3
[ -d "$root/wide-test/shards" ] || tsgrasp generate "${gen[@]}" "${test_gen[@]}" --out "$root/wide-test" --orbit.yaw-step-std-deg 10
[ -d "$root/paper-test/shards" ] || tsgrasp generate "${gen[@]}" "${test_gen[@]}" --out "$root/paper-test"
mkdir -p runs
common=(--checkpoint-every 50 --val-examples 32 --lr 0.0003 --num-workers 0)
for kind in paper wide; do
    for preset in tsgrasp-1-cpu tsgrasp-4-cpu tsgrasp-4-coarse-cpu cgn-cpu; do
        run=runs/v-$kind-$preset
        init=tsgrasp-1 n=$steps
        [ "$preset" = cgn-cpu ] && init=contact-graspnet n=$cgn_steps
        flags=("${common[@]}" --data "$root/$kind-train" --preset "$preset" --init-from "$init" --max-steps "$n" \
               --out "$run")
        [ -d "$run" ] && flags+=(--resume)
        tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
    done
done
wait
weights=runs/viewpoint-weights
mkdir -p "$weights"
python - "$steps" "$cgn_steps" "$weights" <<'PY'
import sys
from pathlib import Path
from tsgrasp.model.pretrained import export_pretrained
out = Path(sys.argv[3])
for kind in ("paper", "wide"):
    for preset, name in (("tsgrasp-1-cpu", "t1"), ("tsgrasp-4-cpu", "t4"), ("tsgrasp-4-coarse-cpu", "t4c"),
                         ("cgn-cpu", "cgn")):
        run = Path(f"runs/v-{kind}-{preset}")
        ck = f"step-{int(sys.argv[2] if preset == 'cgn-cpu' else sys.argv[1]):07d}"
        print(export_pretrained(run, f"{name}-{kind}", f"# {name}-{kind}\n\nviewpoint arm: {run}, {ck}\n",
                                {"checkpoint": ck}, out, checkpoint=ck))
PY
m=t1-paper,t4-paper,t4c-paper,cgn-paper,t1-wide,t4-wide,t4c-wide,cgn-wide
for kind in paper wide; do
    tsgrasp evaluate --data "$root/$kind-test" --weights-dir "$weights" --methods "$m" --scenes 100 \
        --consistency.no-enabled --physics.top-k 1 --out "reports/viewpoint/$kind-test"
done
