#!/usr/bin/env bash
# Issue 13, reports/noisy-training: does fusing frames make a model lose less to a noisy sensor?
# Every clean-trained model collapses under the underwater-stereo sensor model (reports/ablation, 95-97 % of
# AP lost); training on noisy depth (--sensor random: clean, structured-light and underwater-stereo in equal
# shares) is the only recipe that survived it. Here each shipped model (the big-library weights) is continued
# on the same 2 000-scene, 2 000-object training set with --sensor random, all three side by side for the
# same wall time (one thread each, Adam lr 1e-4, 50-step warm-up), then the shipped and the noisy-trained
# models are tested on the 147-object test set clean and through the underwater-stereo model.
# The data sets come from scripts/big_library.sh. A rerun resumes each run (and gives it MINUTES more).
#   bash scripts/noisy_big_library.sh [DATA_ROOT] [MINUTES]
set -euo pipefail
root=${1:-data/big-library}
minutes=${2:-80}
export OMP_NUM_THREADS=1
mkdir -p runs
common=(--data "$root/big-train" --checkpoint-every 100 --val-examples 32 --lr 0.0001 --warmup-steps 50
        --num-workers 0 --max-minutes "$minutes" --sensor random)
for arm in tsgrasp-1-cpu:tsgrasp-1 tsgrasp-4-cpu:tsgrasp-4 cgn-cpu:contact-graspnet; do
    preset=${arm%:*} init=${arm#*:}
    run=runs/noisy-$preset
    flags=("${common[@]}" --preset "$preset" --init-from "$init" --out "$run")
    [ -d "$run/checkpoints" ] && flags+=(--resume)
    tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
done
wait
weights=runs/noisy-weights
mkdir -p "$weights"
python scripts/export_shipped.py --data "$root/big-train" --weights-dir "$weights" \
    --made-by '`scripts/noisy_big_library.sh` makes all three' \
    --run noisy-tsgrasp-4=runs/noisy-tsgrasp-4-cpu --run noisy-tsgrasp-1=runs/noisy-tsgrasp-1-cpu \
    --run noisy-contact-graspnet=runs/noisy-cgn-cpu
for m in tsgrasp-4 tsgrasp-1 contact-graspnet; do
    cp src/tsgrasp/weights/$m.{json,safetensors,md} "$weights/"
done
export OMP_NUM_THREADS=2
methods=tsgrasp-4,tsgrasp-1,contact-graspnet,noisy-tsgrasp-4,noisy-tsgrasp-1,noisy-contact-graspnet
base_flags=(--data "$root/many-test" --scenes 100 --consistency.no-enabled --physics.top-k 1 --weights-dir "$weights")
eval_flags=("${base_flags[@]}" --methods "$methods")
tsgrasp evaluate "${eval_flags[@]}" --out reports/noisy-training/clean
tsgrasp evaluate "${eval_flags[@]}" --sensor underwater-stereo --out reports/noisy-training/underwater
# the control: the noisy-trained TSGrasp-1 inflated into a 4-D net with no further training, beside itself
python scripts/inflate_weights.py --weights-dir "$weights" --source noisy-tsgrasp-1 --like noisy-tsgrasp-4 \
    --name inflated-noisy-tsgrasp-1
infl_flags=("${base_flags[@]}" --methods noisy-tsgrasp-1,inflated-noisy-tsgrasp-1)
tsgrasp evaluate "${infl_flags[@]}" --out reports/noisy-training/inflated/clean
tsgrasp evaluate "${infl_flags[@]}" --sensor underwater-stereo --out reports/noisy-training/inflated/underwater
python scripts/noisy_table.py --reports reports/noisy-training --notes reports/noisy-training/notes.md
