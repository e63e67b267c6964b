#!/usr/bin/env bash
# Issue 13: a noisy-trained Contact-GraspNet at the noisy pair's total budget, so that "TSGrasp-4 >= 1.10 x CGN" can
# be asked under the underwater-stereo model too (reports/noisy-training/hard-bce has only the two TSGrasp models).
# The shipped contact-graspnet (340 min, clean) continued on noisy depth (--sensor random, as the pair) with its own
# preset (cgn-cpu: its hard-negative BCE), Adam lr 1e-4, 50-step warm-up, one thread, for 95 minutes in all: 340 + 95
# = the 435 min of tsgrasp-4-noisy / tsgrasp-1-noisy. --max-minutes counts one session, so a rerun resumes and
# gives it MINUTES more; pass what it still lacks (the log's wall time says where it stands).
#   bash scripts/noisy_cgn.sh [DATA_ROOT] [MINUTES]          # train (resumes)
#   TRAIN=0 TEST=1 bash scripts/noisy_cgn.sh [DATA_ROOT]     # export, then the test sets beside the noisy pair
set -euo pipefail
root=${1:-data}
minutes=${2:-95}
run=runs/ncgn
weights=runs/ncgn-weights
out=reports/noisy-training/noisy-cgn
export OMP_NUM_THREADS=1
if [ "${TRAIN:-1}" = 1 ]; then
    flags=(--data "$root/big-train" --preset cgn-cpu --init-from contact-graspnet --out "$run" --checkpoint-every 100
           --val-examples 32 --lr 0.0001 --warmup-steps 50 --num-workers 0 --max-minutes "$minutes" --sensor random)
    [ -d "$run/checkpoints" ] && flags+=(--resume)
    tsgrasp train "${flags[@]}" >> "$run.log" 2>&1
fi
if [ "${TEST:-0}" = 1 ]; then
    mkdir -p "$weights"
    python scripts/export_shipped.py --data "$root/big-train" --weights-dir "$weights" \
        --made-by '`scripts/noisy_cgn.sh` makes it' --run "contact-graspnet-noisy=$run"
    for m in tsgrasp-4-noisy tsgrasp-1-noisy contact-graspnet; do
        for ext in json safetensors md; do cp "src/tsgrasp/weights/$m.$ext" "$weights/"; done
    done
    bash scripts/noisy_test_sets.sh "$root" "$weights" tsgrasp-4-noisy,tsgrasp-1-noisy,contact-graspnet-noisy,contact-graspnet \
        "$out"
fi
