#!/usr/bin/env bash
# Issue 13, reports/clean-continued: does more clean training lift TSGrasp-4 over TSGrasp-1? The shipped clean
# pair is one start (stage 2's TSGrasp-1) trained 80 more minutes as a 1-frame and as an inflated 4-frame net
# (scripts/big_library.sh). In the noisy line of experiments the 4-D arm's clean AP over the 1-D arm's grew with
# training (deciding set 1.005x after 95 min, 1.026x after 145), so here both shipped models continue for the
# same wall time with the same recipe as their last stage (clean depth, Adam lr 1e-4, 50-step warm-up, one
# thread each, side by side, 2 000-scene big-library training set), fixed before any test evaluation.
# Then every model is evaluated once per set and sensor, beside the shipped pair and Contact-GraspNet so each
# ratio gets a paired interval: the 147-object set with the physics judge, the deciding 400-scene set AP only.
# ARMS (preset:shipped-name pairs) picks which shipped models continue: clean6 continued Contact-GraspNet alone
# for the same 85 minutes, so that all three shipped models have the same training budget (issue 13, item 7).
# An arm may name its export (preset:shipped-name:export-name), e.g. when two arms start from one model:
# clean7 continued tsgrasp-1 as TSGrasp-1 and as coarse fusion, ARMS="tsgrasp-1-cpu:tsgrasp-1
# tsgrasp-4-coarse-cpu:tsgrasp-1:tsgrasp-4-coarse".
# A rerun resumes each run (and gives it MINUTES more); TRAIN=0 skips training and only exports and evaluates.
# UNDERWATER=0 skips the two underwater-stereo evaluations. SHIPPED lists the shipped models copied beside the
# continued ones and evaluated with them (default: the three of issue 13).
# VAL_DATA (a data set whose scenes are all validation, e.g. val51 of scripts/drop_time_taps.sh) first evaluates every
# model on it, into OUT/val, before any test set; TEST=0 stops there (the choice is written down before a test is read).
# clean8 refreshed the coarse-fusion model from the current tsgrasp-1, with its 1-frame control:
# VAL_DATA=data/val51 TEST=0 UNDERWATER=0 SHIPPED="tsgrasp-1 tsgrasp-4-coarse" bash scripts/clean_continue.sh data 55
# clean8 "tsgrasp-1-cpu:tsgrasp-1 tsgrasp-4-coarse-cpu:tsgrasp-1:tsgrasp-4-coarse", then the same with TRAIN=0 TEST=1.
# ALSO lists further weights (path stems, e.g. runs/clean8-weights/clean8-tsgrasp-1) copied beside them and evaluated
# too: clean9 gave tsgrasp-4 and contact-graspnet the 55 minutes clean8's tsgrasp-1 control had, and compares all
# three at that equal budget:
# TRAIN=0 VAL_DATA=data/val51 TEST=0 ALSO=runs/clean8-weights/clean8-tsgrasp-1 SHIPPED="tsgrasp-1 tsgrasp-4
# contact-graspnet tsgrasp-4-coarse" bash scripts/clean_continue.sh data 55 clean9 "tsgrasp-4-cpu:tsgrasp-4
# cgn-cpu:contact-graspnet" (trained beforehand by hand: tsgrasp-4 needs --no-time-taps).
# LARGE_PHYSICS=1 adds the physics judge (top-1) to the deciding set's clean evaluation (clean6 did; cache the
# objects' convex parts first with scripts/decompose_objects.py, 18 min of CoACD for its 286 objects).
#   [TRAIN=0] [ALSO="..."] [VAL_DATA=DIR] [TEST=0] [LARGE_PHYSICS=1] [UNDERWATER=0] [SHIPPED="..."] bash scripts/clean_continue.sh [DATA_ROOT] [MINUTES] [TAG] [ARMS]
set -euo pipefail
root=${1:-data/big-library}
minutes=${2:-85}
tag=${3:-clean5}
arms=${4:-tsgrasp-1-cpu:tsgrasp-1 tsgrasp-4-cpu:tsgrasp-4}
init=runs/$tag-init
mkdir -p "$init"
# the shipped weights as committed, so editing src/tsgrasp/weights later cannot change what a rerun starts from
shipped=${SHIPPED:-tsgrasp-1 tsgrasp-4 contact-graspnet}
for m in $shipped; do
    for ext in json safetensors md; do
        [ -f "$init/$m.$ext" ] || cp "src/tsgrasp/weights/$m.$ext" "$init/$m.$ext"
    done
done
export OMP_NUM_THREADS=1
common=(--data "$root/big-train" --checkpoint-every 100 --val-examples 32 --lr 0.0001 --warmup-steps 50
        --num-workers 0 --max-minutes "$minutes" --init-weights-dir "$init")
exports=() continued=""
for arm in $arms; do
    preset=${arm%%:*} rest=${arm#*:}
    from=${rest%%:*} name=${rest#*:}  # without a third field, name is from
    run=runs/$tag-$preset
    flags=("${common[@]}" --preset "$preset" --init-from "$from" --out "$run")
    [ -d "$run/checkpoints" ] && flags+=(--resume)
    [ "${TRAIN:-1}" = 0 ] || tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
    exports+=(--run "$tag-$name=$run")
    continued+=,$tag-$name
done
wait
weights=runs/$tag-weights
mkdir -p "$weights"
python scripts/export_shipped.py --data "$root/big-train" --weights-dir "$weights" \
    --made-by '`scripts/clean_continue.sh` makes it' "${exports[@]}"
methods=""
for m in $shipped; do
    for ext in json safetensors md; do cp "$init/$m.$ext" "$weights/shipped-$m.$ext"; done
    methods+=,shipped-$m
done
for stem in ${ALSO:-}; do
    for ext in json safetensors md; do cp "$stem.$ext" "$weights/"; done
    methods+=,$(basename "$stem")
done
export OMP_NUM_THREADS=2
methods=${methods#,}$continued
out=reports/clean-continued/$tag
many=(--data "$root/many-test" --scenes 100 --consistency.no-enabled --physics.top-k 1 --weights-dir "$weights"
      --methods "$methods")
judge=(--physics.no-enabled)
[ "${LARGE_PHYSICS:-0}" = 1 ] && judge=(--physics.top-k 1)
large=(--data "$root/large-test" --scenes 400 --consistency.no-enabled --weights-dir "$weights" --methods "$methods")
if [ -n "${VAL_DATA:-}" ]; then
    tsgrasp evaluate --data "$VAL_DATA" --split val --scenes 100 --consistency.no-enabled --physics.no-enabled \
        --weights-dir "$weights" --methods "$methods" --out "$out/val"
fi
[ "${TEST:-1}" = 0 ] && exit 0
tsgrasp evaluate "${many[@]}" --out "$out/many/clean"
tsgrasp evaluate "${large[@]}" "${judge[@]}" --out "$out/large/clean"
[ "${UNDERWATER:-1}" = 0 ] && exit 0
tsgrasp evaluate "${many[@]}" --sensor underwater-stereo --out "$out/many/underwater"
tsgrasp evaluate "${large[@]}" --physics.no-enabled --sensor underwater-stereo --out "$out/large/underwater"
