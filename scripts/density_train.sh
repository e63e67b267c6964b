#!/usr/bin/env bash
# Issue 13, reports/density round 2: the clean trio retrained for sparse frames. Three arms side by side, one thread
# each, MINUTES each, clean depth, Adam lr 1e-4, 50-step warm-up, all at --points-per-frame POINTS: the shipped
# tsgrasp-4 (--no-time-taps, as it was trained), tsgrasp-1 and contact-graspnet. Rules in reports/density/notes.md.
#   bash scripts/density_train.sh [DATA_ROOT] [MINUTES] [POINTS]     # train (a rerun resumes) + export + validation
#   TRAIN=0 VAL=0 TEST=1 bash scripts/density_train.sh [DATA_ROOT]   # the one test evaluation
set -euo pipefail
# shellcheck source=scripts/arms.sh
source "$(dirname "$0")/arms.sh"
root=${1:-data}
minutes=${2:-60}
points=${3:-3000}
tag=${TAG:-sp}
weights=runs/$tag-weights
out=${OUT:-reports/density}
declare -A PRESET=([t4]=tsgrasp-4-cpu [t1]=tsgrasp-1-cpu [cgn]=cgn-cpu)
declare -A FROM=([t4]=tsgrasp-4 [t1]=tsgrasp-1 [cgn]=contact-graspnet)
declare -A EXTRA=([t4]="--no-time-taps" [t1]="" [cgn]="")
arms="t4 t1 cgn"
mkdir -p "$out"
keep_shipped "$weights" tsgrasp-4 tsgrasp-1 contact-graspnet  # the shipped weights as they were when the round began
new=$(for a in $arms; do printf '%s,' "$tag-$a"; done) new=${new%,}
old=shipped-tsgrasp-4,shipped-tsgrasp-1,shipped-contact-graspnet
export OMP_NUM_THREADS=1
if [ "${TRAIN:-1}" = 1 ]; then
    for a in $arms; do
        # shellcheck disable=SC2086  # EXTRA holds flags to split
        train_arm "runs/$tag-$a" --data "$root/big-train" --preset "${PRESET[$a]}" --init-from "shipped-${FROM[$a]}" \
            --init-weights-dir "$weights" --checkpoint-every 100 --val-examples 32 --lr 0.0001 --warmup-steps 50 \
            --num-workers 0 --max-minutes "$minutes" --points-per-frame "$points" ${EXTRA[$a]}
    done
    # shellcheck disable=SC2086  # $arms is a list of names
    export_arms "$root" "$weights" "$tag" '`scripts/density_train.sh` makes them' $arms
fi
common=(--consistency.no-enabled --weights-dir "$weights" --methods "$new,$old" --points-per-frame "$points")
export OMP_NUM_THREADS=2
if [ "${VAL:-1}" = 1 ]; then
    tsgrasp evaluate --data "$root/big-train" --split val --scenes 100 --physics.no-enabled "${common[@]}" \
        --out "$out/sp-val-$points"
fi
if [ "${TEST:-0}" = 1 ]; then
    export OMP_NUM_THREADS=1  # two evaluations side by side: their times are not speed measurements
    tsgrasp evaluate --data "$root/many-test" --scenes 100 --physics.top-k 1 "${common[@]}" \
        --out "$out/sp-many-$points" > "runs/$tag-many.log" 2>&1 &
    tsgrasp evaluate --data "$root/large-test" --scenes 400 --physics.no-enabled "${common[@]}" \
        --out "$out/sp-large-$points" > "runs/$tag-large.log" 2>&1 &
    wait
fi
