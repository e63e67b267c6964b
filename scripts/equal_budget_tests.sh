#!/usr/bin/env bash
# Issue 13, reports/noisy-training/equal-budget: the one test evaluation of a single-frame noisy model continued to
# tsgrasp-4-noisy's budget (scripts/noisy_continue.sh, TAG=eq), after its validation choice (notes.md there). One
# stream at one thread, so that it can run beside the other arm's training: the shipped tsgrasp-4-noisy and the
# continued ARM on the deciding 400-scene set through the underwater-stereo model with physics top-1 in the same run,
# then clean and through the structured-light model; many-test (100 scenes, physics top-1) with the continued model's
# predecessor too, through the underwater-stereo model and clean.
#   bash scripts/equal_budget_tests.sh DATA_ROOT t1|cgn
#   PARTS=large / PARTS=many: one of the two halves (two invocations side by side use both cores)
set -euo pipefail
root=${1:-data}
arm=${2:?which continued arm: t1 or cgn}
declare -A MODEL=([t1]=tsgrasp-1-noisy [cgn]=contact-graspnet-noisy)
pred=shipped-${MODEL[$arm]:?expected t1 or cgn, got $arm}
weights=runs/eq-weights
out=${OUT:-reports/noisy-training/equal-budget}
for ext in json safetensors md; do  # the 4-frame model is not continued in this round: the shipped one is read
    [ -f "$weights/shipped-tsgrasp-4-noisy.$ext" ] || cp "src/tsgrasp/weights/tsgrasp-4-noisy.$ext" "$weights/shipped-tsgrasp-4-noisy.$ext"
done
export OMP_NUM_THREADS=1
common=(--consistency.no-enabled --weights-dir "$weights")
parts=${PARTS:-large many}
if [[ " $parts " == *" large "* ]]; then
    large=("${common[@]}" --methods "shipped-tsgrasp-4-noisy,eq-$arm" --data "$root/large-test" --scenes 400)
    tsgrasp evaluate "${large[@]}" --physics.top-k 1 --sensor underwater-stereo --out "$out/test-large-underwater-$arm"
    tsgrasp evaluate "${large[@]}" --physics.no-enabled --out "$out/test-large-clean-$arm"
    tsgrasp evaluate "${large[@]}" --physics.no-enabled --sensor structured-light \
        --out "$out/test-large-structured-light-$arm"
fi
if [[ " $parts " == *" many "* ]]; then
    many=("${common[@]}" --methods "shipped-tsgrasp-4-noisy,eq-$arm,$pred" --physics.top-k 1 --data "$root/many-test"
          --scenes 100)
    tsgrasp evaluate "${many[@]}" --sensor underwater-stereo --out "$out/test-underwater-$arm"
    tsgrasp evaluate "${many[@]}" --out "$out/test-clean-$arm"
fi
