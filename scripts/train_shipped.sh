#!/usr/bin/env bash
# How the shipped CPU weights were made (issue 13): one generated data set, two stages, runs side by side on
# the same machine (each run limited to one thread), every model with the same total wall-time budget.
#   stage 1: TSGrasp-1 and Contact-GraspNet from scratch (55 min each), exported to src/tsgrasp/weights;
#   stage 2: TSGrasp-4 inflated from the stage-1 TSGrasp-1 (model.inflate) and fine-tuned on 4-frame windows,
#            TSGrasp-4-coarse (coarse fusion, model.fusion) started from it with an identity fusion,
#            TSGrasp-1 and Contact-GraspNet continued from their stage-1 weights (45 min each, lr 3e-4);
#   then exported again, with a confidence temperature fitted on the validation split.
#   bash scripts/train_shipped.sh [DATA_DIR] [STAGE1_MINUTES] [STAGE2_MINUTES]
set -euo pipefail
data=${1:-data/train}
m1=${2:-55}
m2=${3:-45}
[ -d "$data/shards" ] || tsgrasp generate --out "$data" --scenes 400 --workers 2 --seed 0
export OMP_NUM_THREADS=1
common=(--data "$data" --checkpoint-every 50 --val-examples 32)
tsgrasp train "${common[@]}" --preset tsgrasp-1-cpu --out runs/tsgrasp-1-cpu --max-minutes "$m1" > runs/tsgrasp-1-cpu.log 2>&1 &
tsgrasp train "${common[@]}" --preset cgn-cpu --out runs/cgn-cpu --max-minutes "$m1" > runs/cgn-cpu.log 2>&1 &
wait
python scripts/export_shipped.py --data "$data" --run tsgrasp-1=runs/tsgrasp-1-cpu --run contact-graspnet=runs/cgn-cpu
tsgrasp train "${common[@]}" --preset tsgrasp-4-cpu --init-from tsgrasp-1 --lr 0.0003 --out runs/t4-inflated \
    --max-minutes "$m2" > runs/t4-inflated.log 2>&1 &
tsgrasp train "${common[@]}" --preset tsgrasp-1-cpu --init-from tsgrasp-1 --lr 0.0003 --out runs/t1-continued \
    --max-minutes "$m2" > runs/t1-continued.log 2>&1 &
# coarse fusion (model.fusion) from the same stage-1 TSGrasp-1; it was trained after the other three, beside
# lighter jobs, with the stage-1 weights in a directory of their own (--init-weights-dir)
tsgrasp train "${common[@]}" --preset tsgrasp-4-coarse-cpu --init-from tsgrasp-1 --lr 0.0003 --out runs/t4-coarse \
    --max-minutes "$m2" > runs/t4-coarse.log 2>&1 &
tsgrasp train "${common[@]}" --preset cgn-cpu --init-from contact-graspnet --lr 0.0003 --out runs/cgn-continued \
    --max-minutes "$m2" > runs/cgn-continued.log 2>&1 &
wait
python scripts/export_shipped.py --data "$data" --run tsgrasp-4=runs/t4-inflated --run tsgrasp-1=runs/t1-continued \
    --run contact-graspnet=runs/cgn-continued --run tsgrasp-4-coarse=runs/t4-coarse
