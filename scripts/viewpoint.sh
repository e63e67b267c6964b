#!/usr/bin/env bash
# Issue 13, reports/viewpoint: does the 4-frame model gain when its frames show the scene from different
# directions? The paper's orbits (Eqs. 7-9) step the azimuth by N(0, 1 deg) per frame, so a 4-frame window
# spans ~3 deg and adds little a single frame does not show. Here the same scenes are rendered along those
# orbits and along orbits with a 10-deg step; inflated TSGrasp-4, coarse-fusion TSGrasp-4 and TSGrasp-1 are
# fine-tuned from the shipped TSGrasp-1 on each for the same number of steps (one thread each, all side by
# side). A single frame is distributed alike in both sets (only the orbit's step differs), so the two
# TSGrasp-1 arms measure run-to-run variation, and Contact-GraspNet (from the shipped one) is fine-tuned once,
# on the wide set, for 0.75x the steps: its step costs ~1.4x a TSGrasp-4 step here (benchmarks/stream.py:
# 2.00 vs 1.47 s), so about the same wall time. All are evaluated on held-out scenes of both kinds.
#   bash scripts/viewpoint.sh [DATA_ROOT] [STEPS] [CGN_STEPS]
set -euo pipefail
root=${1:-data/viewpoint}
steps=${2:-400}
cgn_steps=${3:-300}
export OMP_NUM_THREADS=1
gen=(--frames 4 --workers 2)
test_gen=(--scenes 100 --trajectories-per-scene 1 --split-fractions 0 0 1 --seed 11)
[ -d "$root/wide-train/shards" ] || tsgrasp generate "${gen[@]}" --out "$root/wide-train" --scenes 1000 --seed 3 --orbit.yaw-step-std-deg 10
[ -d "$root/paper-train/shards" ] || tsgrasp generate "${gen[@]}" --out "$root/paper-train" --scenes 1000 --seed 3
[ -d "$root/wide-test/shards" ] || tsgrasp generate "${gen[@]}" "${test_gen[@]}" --out "$root/wide-test" --orbit.yaw-step-std-deg 10
[ -d "$root/paper-test/shards" ] || tsgrasp generate "${gen[@]}" "${test_gen[@]}" --out "$root/paper-test"
mkdir -p runs
common=(--checkpoint-every 50 --val-examples 32 --lr 0.0003 --num-workers 0)
for arm in paper/tsgrasp-1-cpu paper/tsgrasp-4-cpu paper/tsgrasp-4-coarse-cpu \
       wide/tsgrasp-1-cpu wide/tsgrasp-4-cpu wide/tsgrasp-4-coarse-cpu wide/cgn-cpu; do
    kind=${arm%/*} preset=${arm#*/}
    run=runs/v-$kind-$preset
    init=tsgrasp-1 n=$steps
    [ "$preset" = cgn-cpu ] && init=contact-graspnet n=$cgn_steps
    flags=("${common[@]}" --data "$root/$kind-train" --preset "$preset" --init-from "$init" --max-steps "$n" \
           --out "$run")
    [ -d "$run" ] && flags+=(--resume)
    tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
done
wait
weights=runs/viewpoint-weights
mkdir -p "$weights"
python - "$steps" "$cgn_steps" "$weights" <<'PY'
import sys
from pathlib import Path
from tsgrasp.model.pretrained import export_pretrained
out = Path(sys.argv[3])
names = {"tsgrasp-1-cpu": "t1", "tsgrasp-4-cpu": "t4", "tsgrasp-4-coarse-cpu": "t4c", "cgn-cpu": "cgn"}
for kind in ("paper", "wide"):
    for preset, name in names.items():
        run = Path(f"runs/v-{kind}-{preset}")
        if not run.exists():
            continue
        ck = f"step-{int(sys.argv[2] if preset == 'cgn-cpu' else sys.argv[1]):07d}"
        print(export_pretrained(run, f"{name}-{kind}", f"# {name}-{kind}\n\nviewpoint arm: {run}, {ck}\n",
                                {"checkpoint": ck}, out, checkpoint=ck))
PY
m=t1-paper,t4-paper,t4c-paper,t1-wide,t4-wide,t4c-wide,cgn-wide
for kind in paper wide; do
    tsgrasp evaluate --data "$root/$kind-test" --weights-dir "$weights" --methods "$m" --scenes 100 \
        --consistency.no-enabled --physics.top-k 1 --out "reports/viewpoint/$kind-test"
done
# the shipped models as they are, on the same test sets (what the fine-tuning above changed)
for kind in paper wide; do
    tsgrasp evaluate --data "$root/$kind-test" --methods tsgrasp-1,tsgrasp-4,tsgrasp-4-coarse,contact-graspnet \
        --scenes 100 --consistency.no-enabled --physics.top-k 1 --out "reports/viewpoint/shipped-$kind-test"
done
# the fine-tuning lowered the TSGrasp models; the same arms on paper orbits at lr 1e-4 instead of 3e-4
for preset in tsgrasp-1-cpu tsgrasp-4-cpu; do
    run=runs/lr-paper-$preset
    flags=(--checkpoint-every 50 --val-examples 32 --lr 0.0001 --num-workers 0 --data "$root/paper-train"
           --preset "$preset" --init-from tsgrasp-1 --max-steps "$steps" --out "$run")
    [ -d "$run" ] && flags+=(--resume)
    tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
done
wait
python - "$steps" "$weights" <<'PY'
import sys
from pathlib import Path
from tsgrasp.model.pretrained import export_pretrained
ck = f"step-{int(sys.argv[1]):07d}"
for preset, name in (("tsgrasp-1-cpu", "t1-paper-lr1e-4"), ("tsgrasp-4-cpu", "t4-paper-lr1e-4")):
    run = Path(f"runs/lr-paper-{preset}")
    print(export_pretrained(run, name, f"# {name}\n\nviewpoint arm: {run}, {ck}\n", {"checkpoint": ck},
                            Path(sys.argv[2]), checkpoint=ck))
PY
tsgrasp evaluate --data "$root/paper-test" --weights-dir "$weights" --methods t1-paper-lr1e-4,t4-paper-lr1e-4 \
    --scenes 100 --consistency.no-enabled --physics.top-k 1 --out reports/viewpoint/lr1e-4-paper-test
# is it batch norm? its statistics alone re-estimated on 50 training batches, no optimizer step
python scripts/bn_statistics_probe.py --data "$root/paper-train" --out runs/bn-weights
tsgrasp evaluate --data "$root/paper-test" --weights-dir runs/bn-weights --methods tsgrasp-1-bn-only --scenes 100 \
    --consistency.no-enabled --physics.top-k 1 --out runs/bn-probe-paper-test
# is it the fresh optimizer's first steps? the same fine-tune with a 100-step warm-up (checkpoints 50 and 200)
tsgrasp train --checkpoint-every 50 --val-examples 0 --lr 0.0001 --warmup-steps 100 --num-workers 0 \
    --data "$root/paper-train" --preset tsgrasp-1-cpu --init-from tsgrasp-1 --max-steps 200 --out runs/warm-paper-tsgrasp-1-cpu
# the test sets above hold 6 distinct objects; the same arms on 100 scenes of 147 unseen objects (the shipped
# models on the same set: scripts/big_library.sh, reports/big-library/shipped)
tsgrasp generate --out "$root/many-test" --scenes 100 --frames 4 --trajectories-per-scene 1 \
    --split-fractions 0 0 1 --seed 21 --workers 2 --library.n-objects 1500
tsgrasp evaluate --data "$root/many-test" --weights-dir "$weights" \
    --methods t4-paper-lr1e-4,t1-paper-lr1e-4,t4-paper,t1-paper,cgn-wide --scenes 100 --consistency.no-enabled \
    --physics.top-k 1 --out reports/viewpoint/many-object-test
# why the 6-object test set showed a fine-tuning drop: point AP on the training, validation and test scenes
python scripts/split_ap_probe.py --train "$root/paper-train" --test "$root/paper-test" --model tsgrasp-1 \
    --model t1-paper-lr1e-4="$weights"
