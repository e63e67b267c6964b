#!/usr/bin/env bash
# Issue 13, reports/loss-balance: the one test evaluation of the loss-balance arms, after the choice on the validation
# split is written in notes.md. Every exported arm of the given tags beside the shipped TSGrasp-4, TSGrasp-1 and CGN,
# in one report per test set, so every AP ratio gets a paired interval: many-test (100 scenes, 147 unseen objects)
# with all arms, then the deciding set (large-test, 400 scenes) and many-test through the underwater-stereo model with
# the chosen arms (CHOSEN, default loss2's two) and the shipped three. Physics top-1 with the default checks.
#   bash scripts/loss_balance_test.sh [DATA_ROOT] [TAGS]
# OUT (default reports/loss-balance/test) is where the three reports go.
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
    for ext in json safetensors md; do cp "src/tsgrasp/weights/$m.$ext" "$weights/shipped-$m.$ext"; done
done
export OMP_NUM_THREADS=2
common=(--consistency.no-enabled --physics.top-k 1 --weights-dir "$weights")
out=${OUT:-reports/loss-balance/test}
tsgrasp evaluate "${common[@]}" --data "$root/many-test" --scenes 100 --methods "${all#,},$shipped" --out "$out/many"
tsgrasp evaluate "${common[@]}" --data "$root/large-test" --scenes 400 --methods "$chosen,$shipped" --out "$out/large"
tsgrasp evaluate "${common[@]}" --data "$root/many-test" --scenes 100 --methods "$chosen,$shipped" \
    --sensor underwater-stereo --out "$out/many-underwater"
