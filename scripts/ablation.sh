#!/usr/bin/env bash
# Issue 13's ablation (reports/ablation): stage-2 arms from the stage-1 weights of scripts/train_shipped.sh,
# compared at an equal stage-2 step on the same test scenes, clean and through the underwater-stereo model.
#   bash scripts/ablation.sh TRAIN_DIR TEST_DIR [STEP]
# Run it while the stage-1 weights are the shipped ones (before train_shipped.sh's stage 2 is exported):
# --init-from reads src/tsgrasp/weights. runs/t4-inflated and runs/t1-continued come from train_shipped.sh.
set -euo pipefail
data=$1
test=$2
step=${3:-600}
export OMP_NUM_THREADS=1
common=(--data "$data" --checkpoint-every 50 --val-examples 32 --lr 0.0003 --max-steps "$step")
tsgrasp train "${common[@]}" --preset tsgrasp-4-cpu --init-from tsgrasp-4 --out runs/a-t4-scratch > runs/a-t4-scratch.log 2>&1 &
tsgrasp train "${common[@]}" --preset tsgrasp-2-cpu --init-from tsgrasp-1 --out runs/a-t2-inflated > runs/a-t2-inflated.log 2>&1 &
tsgrasp train "${common[@]}" --preset tsgrasp-4-cpu --init-from tsgrasp-1 --sensor random --out runs/a-t4-noisy > runs/a-t4-noisy.log 2>&1 &
wait
# added later (same stage-1 weights): the 1-frame and coarse-fusion nets on noisy depth, so that the noise
# column compares frame counts under one recipe
tsgrasp train "${common[@]}" --preset tsgrasp-1-cpu --init-from tsgrasp-1 --sensor random --out runs/a-t1-noisy > runs/a-t1-noisy.log 2>&1 &
tsgrasp train "${common[@]}" --preset tsgrasp-4-coarse-cpu --init-from tsgrasp-1 --sensor random --out runs/a-coarse-noisy > runs/a-coarse-noisy.log 2>&1 &
wait
weights=runs/ablation-weights
mkdir -p "$weights"
python - "$step" "$weights" <<'PY'
import sys
from pathlib import Path
from tsgrasp.model.pretrained import export_pretrained
ck, out = f"step-{int(sys.argv[1]):07d}", Path(sys.argv[2])
for run, name in [("runs/a-t4-scratch", "t4-scratch"), ("runs/a-t2-inflated", "t2-inflated"),
                  ("runs/a-t4-noisy", "t4-inflated-noisy-trained"), ("runs/t4-inflated", "t4-inflated"),
                  ("runs/t1-continued", "t1-continued"), ("runs/t4-coarse", "t4-coarse"),
                  ("runs/a-t1-noisy", "t1-noisy-trained"), ("runs/a-coarse-noisy", "t4-coarse-noisy-trained")]:
    print(export_pretrained(Path(run), name, f"# {name}\n\nissue-13 ablation arm: {run}, {ck}\n", {"checkpoint": ck},
                            out, checkpoint=ck))
PY
# t4-coarse (train_shipped.sh's coarse-fusion run) was added later and evaluated alone, into clean-coarse/ and
# underwater-coarse/ (the numbers of a method do not depend on the others evaluated beside it)
m=t1-continued,t2-inflated,t4-inflated,t4-scratch,t4-inflated-noisy-trained
flags=(--data "$test" --weights-dir "$weights" --methods "$m" --scenes 100 --consistency.no-enabled --physics.top-k 1)
tsgrasp evaluate "${flags[@]}" --out reports/ablation/clean
tsgrasp evaluate "${flags[@]}" --out reports/ablation/underwater --sensor underwater-stereo
flags=(--data "$test" --weights-dir "$weights" --methods t4-coarse --scenes 100 --consistency.no-enabled --physics.top-k 1)
tsgrasp evaluate "${flags[@]}" --out reports/ablation/clean-coarse
tsgrasp evaluate "${flags[@]}" --out reports/ablation/underwater-coarse --sensor underwater-stereo
flags=(--data "$test" --weights-dir "$weights" --methods t1-noisy-trained,t4-coarse-noisy-trained --scenes 100
       --consistency.no-enabled --physics.top-k 1)
tsgrasp evaluate "${flags[@]}" --out reports/ablation/clean-noisy-trained
tsgrasp evaluate "${flags[@]}" --out reports/ablation/underwater-noisy-trained --sensor underwater-stereo
N=reports/ablation/clean-noisy-trained,reports/ablation/underwater-noisy-trained
A=reports/ablation/clean,reports/ablation/underwater
C=reports/ablation/clean-coarse,reports/ablation/underwater-coarse
S=reports/cpu-models,reports/cpu-models-underwater
F=reports/coarse-fusion/clean,reports/coarse-fusion/underwater
python scripts/ablation_table.py --out reports/ablation \
    --arm "frames 1, continued=t1-continued@$A" --arm "frames 2, inflated=t2-inflated@$A" \
    --arm "frames 4, inflated=t4-inflated@$A" --arm "frames 4, scratch=t4-scratch@$A" \
    --arm "frames 4, inflated, noisy training=t4-inflated-noisy-trained@$A" \
    --arm "frames 1, noisy training=t1-noisy-trained@$N" \
    --arm "frames 4, coarse fusion=t4-coarse@$C" --arm "frames 4, coarse fusion, noisy training=t4-coarse-noisy-trained@$N" \
    --arm "shipped tsgrasp-4=tsgrasp-4@$S" --arm "shipped tsgrasp-4-coarse=tsgrasp-4-coarse@$F" \
    --arm "shipped tsgrasp-1=tsgrasp-1@$S" --arm "shipped CGN=contact-graspnet@$S" --notes reports/ablation/notes.md
