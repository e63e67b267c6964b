#!/usr/bin/env bash
# Issue 13, reports/frame-dropout: does leaving older frames out of training windows (TrainConfig.frame_dropout)
# lift the clean 4-frame net over the same net trained the same minutes without it, and over TSGrasp-1? Three arms
# side by side, one thread each, MINUTES each, clean depth, Adam lr 1e-4, 50-step warm-up (the clean rounds' recipe,
# scripts/clean_continue.sh): the shipped tsgrasp-4 with --frame-dropout 0.5 (t4drop), the shipped tsgrasp-4 without
# (t4, the control), the shipped tsgrasp-1 (t1, the equal-budget 1-frame arm). Both 4-D arms keep --no-time-taps,
# as tsgrasp-4 was trained. The rules are in reports/frame-dropout/notes.md, fixed before any number was read.
#   bash scripts/frame_dropout.sh [DATA_ROOT] [MINUTES]        # train (a rerun resumes) + export + validation
#   TRAIN=0 TEST=1 bash scripts/frame_dropout.sh [DATA_ROOT]    # the one test evaluation
set -euo pipefail
# shellcheck source=scripts/arms.sh
source "$(dirname "$0")/arms.sh"
root=${1:-data}
minutes=${2:-60}
tag=${TAG:-fd}
weights=runs/$tag-weights
out=${OUT:-reports/frame-dropout}
declare -A PRESET=([t4drop]=tsgrasp-4-cpu [t4]=tsgrasp-4-cpu [t1]=tsgrasp-1-cpu)
declare -A FROM=([t4drop]=tsgrasp-4 [t4]=tsgrasp-4 [t1]=tsgrasp-1)
declare -A EXTRA=([t4drop]="--no-time-taps --frame-dropout 0.5" [t4]="--no-time-taps" [t1]="")
arms="t4drop t4 t1"
mkdir -p "$out"
keep_shipped "$weights" tsgrasp-4 tsgrasp-1 contact-graspnet  # the shipped weights as they were when the round began
new=$(for a in $arms; do printf '%s,' "$tag-$a"; done) new=${new%,}
export OMP_NUM_THREADS=1
if [ "${TRAIN:-1}" = 1 ]; then
    for a in $arms; do
        # shellcheck disable=SC2086  # EXTRA holds flags to split
        train_arm "runs/$tag-$a" --data "$root/big-train" --preset "${PRESET[$a]}" --init-from "shipped-${FROM[$a]}" \
            --init-weights-dir "$weights" --checkpoint-every 100 --val-examples 32 --lr 0.0001 --warmup-steps 50 \
            --num-workers 0 --max-minutes "$minutes" ${EXTRA[$a]}
    done
    # shellcheck disable=SC2086  # $arms is a list of names
    export_arms "$root" "$weights" "$tag" '`scripts/frame_dropout.sh` makes them' $arms
fi
export OMP_NUM_THREADS=2
old=shipped-tsgrasp-4,shipped-tsgrasp-1
if [ "${VAL:-1}" = 1 ] && [ "${TEST:-0}" = 0 ]; then
    tsgrasp evaluate --data "$root/big-train" --split val --scenes 100 --consistency.no-enabled --physics.no-enabled \
        --weights-dir "$weights" --methods "$new,$old" --out "$out/val-clean"
fi
if [ "${TEST:-0}" = 1 ]; then
    FEW=$new LARGE_SENSORS=none bash scripts/noisy_test_sets.sh "$root" "$weights" "$new,$old,shipped-contact-graspnet" \
        "$out" none
fi
