#!/usr/bin/env bash
# Issue 13, reports/noisy-training/hard-bce: the loss chosen for the clean models (keep the hardest quarter of the BCE
# terms, reports/loss-balance/notes.md) trained into the noisy pair, which still had the paper's averaged BCE. Both
# shipped noisy models are continued on noisy depth (--sensor random: clean, structured-light or underwater-stereo in
# equal shares per example) with --bce-top-fraction 0.25, Adam lr 1e-4, 50-step warm-up, one thread each, side by
# side, same wall time; TSGrasp-4-noisy continues as the 4-D net it is (no new inflation).
# Rule, fixed before any number was read: a continued model replaces its shipped predecessor if its validation AP
# under the underwater-stereo model (big-train's held-out objects, 100 frames) is at least the predecessor's; the
# test sets are read once, after that choice, by the second half (TEST=1): many-test clean, underwater-stereo and
# structured-light with physics top-1, and the deciding large-test (400 scenes) underwater-stereo and clean.
#   bash scripts/noisy_hard_bce.sh [DATA_ROOT] [MINUTES]        # train + validation (a rerun resumes)
#   TRAIN=0 TEST=1 bash scripts/noisy_hard_bce.sh [DATA_ROOT]    # the one test evaluation
set -euo pipefail
root=${1:-data}
minutes=${2:-50}
tag=nhb
weights=runs/$tag-weights
out=reports/noisy-training/hard-bce
mkdir -p "$weights"
for m in tsgrasp-4-noisy tsgrasp-1-noisy; do
    for ext in json safetensors md; do
        [ -f "$weights/shipped-$m.$ext" ] || cp "src/tsgrasp/weights/$m.$ext" "$weights/shipped-$m.$ext"
    done
done
export OMP_NUM_THREADS=1
if [ "${TRAIN:-1}" = 1 ]; then
    for arm in t4:tsgrasp-4-cpu:shipped-tsgrasp-4-noisy t1:tsgrasp-1-cpu:shipped-tsgrasp-1-noisy; do
        IFS=: read -r name preset from <<< "$arm"
        run=runs/$tag-$name
        flags=(--data "$root/big-train" --preset "$preset" --init-from "$from" --init-weights-dir "$weights"
               --out "$run" --checkpoint-every 100 --val-examples 32 --lr 0.0001 --warmup-steps 50 --num-workers 0
               --max-minutes "$minutes" --sensor random --bce-top-fraction 0.25)
        [ -d "$run/checkpoints" ] && flags+=(--resume)
        tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
    done
    wait
    python scripts/export_shipped.py --data "$root/big-train" --weights-dir "$weights" \
        --made-by '`scripts/noisy_hard_bce.sh` makes both' --run "$tag-t4=runs/$tag-t4" --run "$tag-t1=runs/$tag-t1"
fi
export OMP_NUM_THREADS=2
methods=$tag-t4,$tag-t1,shipped-tsgrasp-4-noisy,shipped-tsgrasp-1-noisy
if [ "${VAL:-1}" = 1 ] && [ "${TEST:-0}" = 0 ]; then
    val=(--data "$root/big-train" --split val --scenes 100 --consistency.no-enabled --physics.no-enabled
         --weights-dir "$weights" --methods "$methods")
    tsgrasp evaluate "${val[@]}" --sensor underwater-stereo --out "$out/val-underwater"
    tsgrasp evaluate "${val[@]}" --out "$out/val-clean"
fi
if [ "${TEST:-0}" = 1 ]; then
    bash scripts/noisy_test_sets.sh "$root" "$weights" "$methods" "$out" "none underwater-stereo structured-light"
fi
