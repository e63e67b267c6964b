#!/usr/bin/env bash
# Issue 13, reports/loss-balance: the one test evaluation of the loss-balance arms, after the choice on the validation
# split is written in notes.md. Every exported arm of the given tags beside the shipped TSGrasp-4, TSGrasp-1 and CGN,
# in one report per test set, so every AP ratio gets a paired interval: many-test (100 scenes, 147 unseen objects)
# with all arms, then the deciding set (large-test, 400 scenes) and many-test through the underwater-stereo model with
# the chosen arms (CHOSEN, default loss2's two) and the shipped three. Physics top-1 with the default checks.
#   bash scripts/loss_balance_test.sh [DATA_ROOT] [TAGS]
# SKIP_MANY=1 skips the many-test report (already written).
# OUT (default reports/loss-balance/test) is where the three reports go. LARGE_PHYSICS=0 scores the deciding set
# without the physics judge: on a fresh machine the first physics run decomposes every test object (CoACD, ~12 s
# each at one thread: ~1 h for its 286), which a session may not have.
set -euo pipefail
root=${1:-data}
tags=${2:-loss1 loss2}
chosen=${CHOSEN:-loss2-t1,loss2-t4}
weights=runs/loss-test-weights
mkdir -p "$weights"
all=""
for tag in $tags; do
    for f in runs/$tag-weights/$tag-*.json; do
        name=$(basename "$f" .json)
        for ext in json safetensors md; do cp "runs/$tag-weights/$name.$ext" "$weights/"; done
        all+=,$name
    done
done
shipped=shipped-tsgrasp-4,shipped-tsgrasp-1,shipped-contact-graspnet
for m in tsgrasp-4 tsgrasp-1 contact-graspnet; do
    # kept once copied: after the arms are shipped, src/tsgrasp/weights holds them, not the models they replaced
    for ext in json safetensors md; do
        [ -f "$weights/shipped-$m.$ext" ] || cp "src/tsgrasp/weights/$m.$ext" "$weights/shipped-$m.$ext"
    done
done
export OMP_NUM_THREADS=2
common=(--consistency.no-enabled --physics.top-k 1 --weights-dir "$weights")
out=${OUT:-reports/loss-balance/test}
large=()
[ "${LARGE_PHYSICS:-1}" = 0 ] && large=(--physics.no-enabled)
[ "${SKIP_MANY:-0}" = 1 ] || tsgrasp evaluate "${common[@]}" --data "$root/many-test" --scenes 100 \
    --methods "${all#,},$shipped" --out "$out/many"
# side by side, one core each: the deciding set and many-test through the underwater-stereo model
tsgrasp evaluate "${common[@]}" "${large[@]}" --data "$root/large-test" --scenes 400 --methods "$chosen,$shipped" \
    --out "$out/large" &
large_pid=$!
tsgrasp evaluate "${common[@]}" --data "$root/many-test" --scenes 100 --methods "$chosen,$shipped" \
    --sensor underwater-stereo --out "$out/many-underwater" &
wait "$large_pid"
wait $!
