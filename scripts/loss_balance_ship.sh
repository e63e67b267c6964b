#!/usr/bin/env bash
# Issue 13, reports/loss-balance/ship: the chosen loss (hard-negative BCE, notes.md) trained into the models that are
# shipped, with Contact-GraspNet given the same extra budget beside them. The loss1/loss2 runs that chose the loss
# were lost with their machine before they were shipped; this is their recipe again with only the winning arms:
# stage 1, the shipped TSGrasp-1 continued with hard BCE (ship1-t1); stage 2, from it, TSGrasp-1 continued and its
# 4-D inflation (ship2-t1, ship2-t4); all along both stages, the shipped CGN continued with its own preset
# (shipcgn-cgn), so at every moment CGN and the TSGrasp runs share the machine's cores alike (one thread each). Then
# the one test evaluation (many-test, the deciding large-test, many-test underwater) beside the shipped three.
#   bash scripts/loss_balance_ship.sh [DATA_ROOT] [STAGE1_MIN] [STAGE2_MIN]
# A rerun resumes every run; pass the minutes each stage still lacks (`--max-minutes` counts one session).
set -euo pipefail
root=${1:-data}
first=${2:-45}
second=${3:-40}
VAL_OUT=reports/loss-balance/ship/shipcgn-val ARMS="cgn=--preset,cgn-cpu" FROM=contact-graspnet bash scripts/loss_balance.sh "$root" $((first + second)) shipcgn &
cgn=$!
VAL_OUT=reports/loss-balance/ship/ship1-val ARMS="t1=--bce-top-fraction,0.25" bash scripts/loss_balance.sh "$root" "$first" ship1
VAL_OUT=reports/loss-balance/ship/ship2-val ARMS="t1=--bce-top-fraction,0.25 t4=--preset,tsgrasp-4-cpu,--bce-top-fraction,0.25" FROM=ship1-t1 \
    FROM_DIR=runs/ship1-weights bash scripts/loss_balance.sh "$root" "$second" ship2
wait "$cgn"
CHOSEN=ship2-t1,ship2-t4,shipcgn-cgn OUT=reports/loss-balance/ship/test \
    bash scripts/loss_balance_test.sh "$root" "ship2 shipcgn"
