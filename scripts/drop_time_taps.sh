#!/usr/bin/env bash
# Issue 14: the shipped TSGrasp-4 with the time taps of its submanifold kernels dropped
# (`model.inflate.without_time_taps`), evaluated on the test sets the README quotes beside the model as it was.
# The choice is made on a validation set first (val51: clean for tsgrasp-4, underwater-stereo for the noisy twin,
# which kept its taps); the test sets only measure what was chosen.
#
#   bash scripts/drop_time_taps.sh DATA_ROOT WEIGHTS_DIR [OUT]
#
# DATA_ROOT holds many-test, large-test (see reports/measurements.md for their `tsgrasp generate` commands) and
# val51 (`--scenes 100 --split-fractions 0 1 0 --seed 51 --library.n-objects 1500`); WEIGHTS_DIR the shipped
# records as they were plus NAME-notime for tsgrasp-4 and tsgrasp-4-noisy
# (scripts/export_shipped.py --drop-time-taps NAME --out-dir WEIGHTS_DIR, then rename).
set -euo pipefail
root=$1; weights=$2; out=${3:-reports/time-taps/dropped}
clean="tsgrasp-4-notime tsgrasp-4 tsgrasp-1 contact-graspnet"
ev() { tsgrasp evaluate --weights-dir "$weights" --consistency.no-enabled "$@"; }
if [ ! -f "$out/val/report.md" ]; then
  ev --data "$root/val51" --split val --out "$out/val" --methods tsgrasp-4 tsgrasp-4-notime tsgrasp-1 --physics.no-enabled
  ev --data "$root/val51" --split val --out "$out/val-noisy-underwater" --methods tsgrasp-4-noisy tsgrasp-4-noisy-notime \
     tsgrasp-1-noisy --sensor underwater-stereo --physics.no-enabled
fi
[ -f "$out/large/report.md" ] || ev --data "$root/large-test" --scenes 400 --out "$out/large" --methods $clean --physics.no-enabled
[ -f "$out/many/report.md" ] || ev --data "$root/many-test" --out "$out/many" --methods $clean --physics.top-k 1
[ -f "$out/many-structured-light/report.md" ] || ev --data "$root/many-test" --out "$out/many-structured-light" \
  --methods $clean --sensor structured-light --physics.top-k 1
[ -f "$out/many-underwater/report.md" ] || ev --data "$root/many-test" --out "$out/many-underwater" \
  --methods $clean --sensor underwater-stereo --physics.top-k 1
[ -f "$out/large-structured-light/report.md" ] || ev --data "$root/large-test" --scenes 400 \
  --out "$out/large-structured-light" --methods $clean --sensor structured-light --physics.no-enabled
[ -f "$out/large-physics/report.md" ] || ev --data "$root/large-test" --scenes 400 --out "$out/large-physics" \
  --methods tsgrasp-4-notime tsgrasp-4 tsgrasp-1 --physics.top-k 1
