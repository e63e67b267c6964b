#!/usr/bin/env bash
# Issue 13, reports/loss-balance: the loss balance of the TSGrasp recipe, chosen by experiment. Contact-GraspNet's
# preset keeps the hardest quarter of its BCE terms (its paper's hard-negative mining) and leads TSGrasp-1 at the
# same budget; TSGrasp's preset averages every term, with ADD-S weighted 10 as in the paper. Every arm continues the
# shipped TSGrasp-1 on big-train (the clean5-7 recipe: Adam lr 1e-4, 50-step warm-up, one thread each, side by
# side, same wall time) and differs only in its loss flags. Selection is on big-train's validation split (held-out
# objects, never a test set); the test sets are read once, after the choice is written down in notes.md.
#   bash scripts/loss_balance.sh [DATA_ROOT] [MINUTES] [TAG]
# ARMS: name=flag,flag,... (flags joined by commas, later ones win, so `--preset,tsgrasp-4-cpu` trains the 4-D
# inflation), default the control, CGN's BCE and a lighter ADD-S. FROM (default tsgrasp-1) is the record every arm
# starts from, read from FROM_DIR (default the shipped weights): loss2 started from loss1's winner,
# ARMS="t1=--bce-top-fraction,0.25 t4=--preset,tsgrasp-4-cpu,--bce-top-fraction,0.25" FROM=loss1-hard
# FROM_DIR=runs/loss1-weights.
# VAL_OUT (default reports/loss-balance/TAG/val) is where the validation report goes. EXTRA ("name=dir ...") adds
# exported models to it (copied into the arms' weights directory), so every ratio to them gets a paired interval.
# TRAIN=0 skips training (export and evaluate what the runs hold); a rerun resumes every arm. The test sets are
# read by scripts/loss_balance_test.sh, once the choice is written down.
set -euo pipefail
root=${1:-data}
minutes=${2:-50}
tag=${3:-loss1}
arms=${ARMS:-control= hard=--bce-top-fraction,0.25 adds3=--adds-weight,3}
from=${FROM:-tsgrasp-1}
from_dir=${FROM_DIR:-src/tsgrasp/weights}
init=runs/$tag-init
mkdir -p "$init"
for ext in json safetensors md; do [ -f "$init/$from.$ext" ] || cp "$from_dir/$from.$ext" "$init/"; done
export OMP_NUM_THREADS=1
exports=() methods=""
for arm in $arms; do
    name=${arm%%=*} extra=${arm#*=}
    run=runs/$tag-$name
    flags=(--data "$root/big-train" --preset tsgrasp-1-cpu --init-from "$from" --init-weights-dir "$init"
           --out "$run" --checkpoint-every 100 --val-examples 32 --lr 0.0001 --warmup-steps 50 --num-workers 0
           --max-minutes "$minutes")
    [ -n "$extra" ] && IFS=, read -r -a more <<< "$extra" && flags+=("${more[@]}")
    [ -d "$run/checkpoints" ] && flags+=(--resume)
    [ "${TRAIN:-1}" = 0 ] || tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
    exports+=(--run "$tag-$name=$run")
    methods+=,$tag-$name
done
wait
weights=runs/$tag-weights
mkdir -p "$weights"
python scripts/export_shipped.py --data "$root/big-train" --weights-dir "$weights" \
    --made-by '`scripts/loss_balance.sh` makes it' "${exports[@]}"
for extra in ${EXTRA:-}; do
    name=${extra%%=*}
    for ext in json safetensors md; do cp "${extra#*=}/$name.$ext" "$weights/"; done
    methods+=,$name
done
export OMP_NUM_THREADS=2
tsgrasp evaluate --data "$root/big-train" --split val --scenes 100 --consistency.no-enabled --physics.no-enabled \
    --weights-dir "$weights" --methods "${methods#,}" --out "${VAL_OUT:-reports/loss-balance/$tag/val}"
