#!/usr/bin/env bash
# Issue 13: the one test evaluation of noisy-trained models (scripts/noisy_hard_bce.sh, scripts/noisy_cgn.sh), two
# streams side by side, one core each: many-test (100 scenes, physics top-1) through each of SENSORS in turn, and
# the deciding large-test (400 scenes, no physics) through the underwater-stereo model, then clean.
#   bash scripts/noisy_test_sets.sh DATA_ROOT WEIGHTS_DIR METHODS OUT [SENSORS]
# SENSORS (default "none underwater-stereo"): the sensor models of the many-test reports, written to OUT/test-clean,
# OUT/test-underwater, OUT/test-structured-light. FEW (default METHODS): the methods of the 400-scene reports and of the
# many-test sensors after the first two, e.g. continued models alone where their predecessors' numbers on those sets
# are in earlier reports (the first two many-test reports keep METHODS, for paired continued / previous ratios).
# LARGE_SENSORS (default "underwater-stereo none"): the sensor models of the 400-scene reports, in turn.
set -euo pipefail
root=$1 weights=$2 methods=$3 out=$4
sensors=${5:-none underwater-stereo}
few=${FEW:-$methods}
export OMP_NUM_THREADS=1
common=(--consistency.no-enabled --weights-dir "$weights")
large=("${common[@]}" --methods "$few" --physics.no-enabled --data "$root/large-test" --scenes 400)
(for sensor in ${LARGE_SENSORS:-underwater-stereo none}; do
    case $sensor in none) name=clean ;; underwater-stereo) name=underwater ;; *) name=$sensor ;; esac
    tsgrasp evaluate "${large[@]}" --sensor "$sensor" --out "$out/test-large-$name"
 done) &
many=("${common[@]}" --physics.top-k 1 --data "$root/many-test" --scenes 100)
n=0
for sensor in $sensors; do
    case $sensor in none) name=clean ;; underwater-stereo) name=underwater ;; *) name=$sensor ;; esac
    n=$((n + 1))
    tsgrasp evaluate "${many[@]}" --methods "$([ "$n" -le 2 ] && echo "$methods" || echo "$few")" --sensor "$sensor" \
        --out "$out/test-$name"
done
wait
