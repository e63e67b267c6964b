#!/usr/bin/env bash
# Issue 13, reports/noisy-training/continued: all three shipped noisy models (tsgrasp-4-noisy, tsgrasp-1-noisy,
# contact-graspnet-noisy, 435-436 min each) continued MINUTES more on noisy depth, side by side, one thread each, so
# their budgets stay equal: --sensor random (clean, structured-light or underwater-stereo per example), each with its
# own preset's loss (all three keep the hardest quarter of the BCE terms), Adam lr 1e-4, 50-step warm-up. The 4-D
# net continues as the 4-D net it is.
# Rule, fixed before any number was read (as in ../hard-bce): a continued model replaces its shipped predecessor if
# its validation AP under the underwater-stereo model (big-train's held-out objects, 100 frames) is at least the
# predecessor's; the test sets are read once, after that choice (TEST=1, scripts/noisy_test_sets.sh: many-test through
# the underwater-stereo model and clean with the continued models and their predecessors, then through the
# structured-light model, and the 400-scene large-test underwater and clean, with the continued models alone).
# ARMS (default "t4 t1 cgn"): which of the three to continue (scripts/noisy_hard_bce.sh: the two TSGrasp models).
#   bash scripts/noisy_continue.sh [DATA_ROOT] [MINUTES]        # train (a rerun resumes) + validation
#   TRAIN=0 TEST=1 bash scripts/noisy_continue.sh [DATA_ROOT]    # the one test evaluation
set -euo pipefail
# shellcheck source=scripts/arms.sh
source "$(dirname "$0")/arms.sh"
root=${1:-data}
minutes=${2:-50}
tag=${TAG:-nc}
weights=runs/$tag-weights
out=${OUT:-reports/noisy-training/continued}
arms=${ARMS:-t4 t1 cgn}
declare -A PRESET=([t4]=tsgrasp-4-cpu [t1]=tsgrasp-1-cpu [cgn]=cgn-cpu)
declare -A MODEL=([t4]=tsgrasp-4-noisy [t1]=tsgrasp-1-noisy [cgn]=contact-graspnet-noisy)
new=$(for a in $arms; do printf '%s,' "$tag-$a"; done) new=${new%,}
old=$(for a in $arms; do printf '%s,' "shipped-${MODEL[$a]}"; done) old=${old%,}
# shellcheck disable=SC2046  # one model name per word
keep_shipped "$weights" $(for a in $arms; do echo "${MODEL[$a]}"; done)
export OMP_NUM_THREADS=1
if [ "${TRAIN:-1}" = 1 ]; then
    for name in $arms; do
        train_arm "runs/$tag-$name" --data "$root/big-train" --preset "${PRESET[$name]}" \
            --init-from "shipped-${MODEL[$name]}" --init-weights-dir "$weights" --checkpoint-every 100 --val-examples 32 \
            --lr 0.0001 --warmup-steps 50 --num-workers 0 --max-minutes "$minutes" --sensor random
    done
    # shellcheck disable=SC2086  # $arms is a list of names
    export_arms "$root" "$weights" "$tag" "\`scripts/${MADE_BY:-noisy_continue.sh}\` makes them" $arms
fi
export OMP_NUM_THREADS=2
if [ "${VAL:-1}" = 1 ] && [ "${TEST:-0}" = 0 ]; then
    val=(--data "$root/big-train" --split val --scenes 100 --consistency.no-enabled --physics.no-enabled
         --weights-dir "$weights" --methods "$new,$old")
    tsgrasp evaluate "${val[@]}" --sensor underwater-stereo --out "$out/val-underwater"
    tsgrasp evaluate "${val[@]}" --out "$out/val-clean"
fi
if [ "${TEST:-0}" = 1 ]; then
    FEW=${FEW-$new} LARGE_SENSORS=${LARGE_SENSORS:-underwater-stereo none structured-light} \
        bash scripts/noisy_test_sets.sh "$root" "$weights" "$new,$old" "$out" \
        "${SENSORS:-underwater-stereo none structured-light}"
fi
