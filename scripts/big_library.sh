#!/usr/bin/env bash
# Issue 13, reports/big-library: the three models continued on 20x as many training objects, tested on many.
# The shipped models were trained on 400 scenes of ~80 training objects and every earlier test set held 6-10
# distinct objects (a 100-object library puts ~10 % in the test split). Here: a training set of 2 000 scenes
# built from a 2 000-object library (~1 600 training shapes), a test set of 100 scenes of 147 unseen shapes
# (a 1 500-object library, of which only the test split is built), and one fine-tuning stage for each model
# from its shipped weights: TSGrasp-1 continued, TSGrasp-4 inflated from the shipped TSGrasp-1, CGN
# continued; all three side by side on the same machine for the same wall time (one thread each), Adam lr
# 1e-4 with a 50-step warm-up. A rerun resumes each run (and gives it MINUTES more).
#   bash scripts/big_library.sh [DATA_ROOT] [MINUTES]
set -euo pipefail
root=${1:-data/big-library}
minutes=${2:-75}
export OMP_NUM_THREADS=1
tsgrasp generate --out "$root/many-test" --scenes 100 --frames 4 --trajectories-per-scene 1 \
    --split-fractions 0 0 1 --seed 21 --workers 2 --library.n-objects 1500
tsgrasp generate --out "$root/big-train" --scenes 2000 --frames 4 --seed 5 --workers 2 --library.n-objects 2000
mkdir -p runs
common=(--data "$root/big-train" --checkpoint-every 100 --val-examples 32 --lr 0.0001 --warmup-steps 50
        --num-workers 0 --max-minutes "$minutes")
for arm in tsgrasp-1-cpu:tsgrasp-1 tsgrasp-4-cpu:tsgrasp-1 cgn-cpu:contact-graspnet; do
    preset=${arm%:*} init=${arm#*:}
    run=runs/big-$preset
    flags=("${common[@]}" --preset "$preset" --init-from "$init" --out "$run")
    [ -d "$run/checkpoints" ] && flags+=(--resume)
    tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
done
wait
weights=runs/big-weights
python scripts/export_shipped.py --data "$root/big-train" --weights-dir "$weights" \
    --run tsgrasp-4=runs/big-tsgrasp-4-cpu --run tsgrasp-1=runs/big-tsgrasp-1-cpu --run contact-graspnet=runs/big-cgn-cpu
# the shipped models (as of commit 0e20947) beside the continued ones, so one report holds all six and every
# AP ratio gets a paired interval; then the same with the hand check ranking the executed grasps
for m in tsgrasp-4 tsgrasp-1 contact-graspnet; do
    for ext in json safetensors md; do
        git show "0e20947:src/tsgrasp/weights/$m.$ext" > "$weights/shipped-$m.$ext"
    done
done
methods=tsgrasp-4,tsgrasp-1,contact-graspnet,shipped-tsgrasp-4,shipped-tsgrasp-1,shipped-contact-graspnet
eval_flags=(--data "$root/many-test" --scenes 100 --consistency.no-enabled --physics.top-k 1 --weights-dir "$weights"
            --methods "$methods")
tsgrasp evaluate "${eval_flags[@]}" --out reports/big-library/all
tsgrasp evaluate "${eval_flags[@]}" --physics.collision-check --out reports/big-library/all-hand-check
(cd scripts && python big_library_table.py --reports ../reports/big-library --notes ../reports/big-library/notes.md)
