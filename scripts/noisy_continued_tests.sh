#!/usr/bin/env bash
# Issue 13, the one test evaluation of a continued noisy round after its validation choice (its notes.md), two
# streams side by side, one core each: the models that ship (SHIP) on the deciding 400-scene set through the
# underwater-stereo model with physics top-1 in the same run, then clean, then through the structured-light model;
# many-test (100 scenes, physics top-1) scores ALL (continued and shipped) through the underwater-stereo model,
# then clean. Defaults: reports/noisy-training/continued2 (nc2-t4 and nc2-cgn replaced their predecessors, the
# shipped tsgrasp-1-noisy was kept).
#   bash scripts/noisy_continued_tests.sh DATA_ROOT
#   TAG=nc3 OUT=reports/noisy-training/continued3 SHIP=... ALL=... bash scripts/noisy_continued_tests.sh DATA_ROOT
# (For the reports in continued2 the two later 400-scene runs were started by hand, with these arguments, on the
# core the many-test stream had freed.)
set -euo pipefail
root=${1:-data}
tag=${TAG:-nc2}
out=${OUT:-reports/noisy-training/continued2}
common=(--consistency.no-enabled --weights-dir "runs/$tag-weights")
ship=${SHIP:-nc2-t4,shipped-tsgrasp-1-noisy,nc2-cgn}
all=${ALL:-nc2-t4,nc2-t1,nc2-cgn,shipped-tsgrasp-4-noisy,shipped-tsgrasp-1-noisy,shipped-contact-graspnet-noisy}
export OMP_NUM_THREADS=1
large=("${common[@]}" --methods "$ship" --data "$root/large-test" --scenes 400)
(tsgrasp evaluate "${large[@]}" --physics.top-k 1 --sensor underwater-stereo --out "$out/test-large-underwater"
 tsgrasp evaluate "${large[@]}" --physics.no-enabled --out "$out/test-large-clean"
 tsgrasp evaluate "${large[@]}" --physics.no-enabled --sensor structured-light --out "$out/test-large-structured-light") &
many=("${common[@]}" --methods "$all" --physics.top-k 1 --data "$root/many-test" --scenes 100)
tsgrasp evaluate "${many[@]}" --sensor underwater-stereo --out "$out/test-underwater"
tsgrasp evaluate "${many[@]}" --out "$out/test-clean"
wait
