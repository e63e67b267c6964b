#!/usr/bin/env bash
# Issue 13, reports/time-taps: does the 4-D TSGrasp-4 gain over TSGrasp-1 when its time taps are allowed to learn?
# Inflation leaves every kernel offset that reads another frame at zero, and the shipped TSGrasp-4's 181 fine-tune
# steps at lr 1e-4 moved them to 1.3-1.9 % of its other taps' RMS (scripts/time_tap_sizes.py). Each arm repeats the
# shipped TSGrasp-4's last stage exactly (from ship1-t1, hard BCE, lr 1e-4, 50-step warm-up, 181 steps, seed 0: the
# same batches) with --time-tap-lr-scale S; the validation report holds ship2-t4 (S = 1, the shipped tsgrasp-4) and
# ship2-t1 beside the arms, so every ratio is paired. Equal steps rather than equal minutes: the arms run beside other
# work, and their steps cost what ship2-t4's cost (the scale adds one copy of the time taps per step).
#   bash scripts/time_taps.sh [DATA_ROOT] [SCALES]          (default SCALES "10 30")
# TEST=ARM (e.g. TEST=tap-tap10) instead runs the one test evaluation of the arm chosen on validation (write the
# choice in reports/time-taps/README.md first): many-test (physics top-1) and the deciding large-test (PHYSICS_LARGE=0:
# without physics), beside ship2-t4, ship2-t1 and shipcgn-cgn.
set -euo pipefail
root=${1:-data}
scales=${2:-10 30}
if [ -n "${TEST:-}" ]; then
    weights=runs/tap-weights
    for m in ship2-t4 ship2-t1; do for ext in json safetensors md; do cp -n runs/ship2-weights/$m.$ext "$weights/"; done; done
    for ext in json safetensors md; do cp -n runs/shipcgn-weights/shipcgn-cgn.$ext "$weights/"; done
    methods=$TEST,ship2-t4,ship2-t1,shipcgn-cgn
    common=(--consistency.no-enabled --physics.top-k 1 --weights-dir "$weights" --methods "$methods")
    large=()
    [ "${PHYSICS_LARGE:-1}" = 0 ] && large=(--physics.no-enabled)
    export OMP_NUM_THREADS=1
    tsgrasp evaluate "${common[@]}" --data "$root/many-test" --scenes 100 --out reports/time-taps/test/many &
    tsgrasp evaluate "${common[@]}" "${large[@]}" --data "$root/large-test" --scenes 400 --out reports/time-taps/test/large
    wait
    exit 0
fi
common=--preset,tsgrasp-4-cpu,--bce-top-fraction,0.25,--max-steps,181
arms=""
for s in $scales; do arms+=" tap$s=$common,--time-tap-lr-scale,$s"; done
VAL_OUT=reports/time-taps/val ARMS="${arms# }" FROM=ship1-t1 FROM_DIR=runs/ship1-weights \
    EXTRA="ship2-t4=runs/ship2-weights ship2-t1=runs/ship2-weights" bash scripts/loss_balance.sh "$root" 120 tap
python scripts/time_tap_sizes.py ship2-t4 $(for s in $scales; do printf 'tap-tap%s ' "$s"; done) \
    --weights-dir runs/ship2-weights --weights-dir runs/tap-weights
