#!/usr/bin/env bash
# Issue 13, reports/noisy-training/from-inflated: the next experiment after the control of
# scripts/noisy_big_library.sh. There the 4-D net started from the shipped (clean) TSGrasp-4 and lost +9.5
# points more AP to the underwater sensor than TSGrasp-1; the noisy TSGrasp-1 merely inflated into a 4-D net
# already lost +5.5 points more. Here both arms start from the same weights, the noisy-trained TSGrasp-1
# (runs/noisy-weights, made by scripts/noisy_big_library.sh): one continues as a 1-frame net, one is inflated
# (model.inflate, identical outputs on 4 identical frames) and trained on 4-frame windows, so the only
# difference is what 4-D training learns about time under noise. Same recipe as noisy_big_library.sh (noisy
# depth --sensor random, Adam lr 1e-4, 50-step warm-up, one thread each, side by side, same wall time); fixed
# before any test evaluation. A rerun resumes each run (and gives it MINUTES more). TAG names the runs, weights
# and report (default noisy2); a new TAG with FROM_TAG continues copies of FROM_TAG's runs instead.
#   bash scripts/noisy_from_inflated.sh [DATA_ROOT] [MINUTES] [TAG] [FROM_TAG]
set -euo pipefail
root=${1:-data/big-library}
minutes=${2:-60}
tag=${3:-noisy2}
from_tag=${4:-}
src=runs/noisy-weights
export OMP_NUM_THREADS=1
[ -f "$src/noisy-tsgrasp-1.safetensors" ] || { echo "needs $src from scripts/noisy_big_library.sh" >&2; exit 1; }
common=(--data "$root/big-train" --checkpoint-every 100 --val-examples 32 --lr 0.0001 --warmup-steps 50
        --num-workers 0 --max-minutes "$minutes" --sensor random --init-from noisy-tsgrasp-1
        --init-weights-dir "$src")
for preset in tsgrasp-1-cpu tsgrasp-4-cpu; do
    run=runs/$tag-$preset
    if [ -n "$from_tag" ] && [ ! -d "$run" ]; then cp -r "runs/$from_tag-$preset" "$run"; fi
    flags=("${common[@]}" --preset "$preset" --out "$run")
    [ -d "$run/checkpoints" ] && flags+=(--resume)
    tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
done
wait
weights=runs/$tag-weights
mkdir -p "$weights"
python scripts/export_shipped.py --data "$root/big-train" --weights-dir "$weights" \
    --made-by '`scripts/noisy_from_inflated.sh` makes both' \
    --run "$tag-tsgrasp-4=runs/$tag-tsgrasp-4-cpu" --run "$tag-tsgrasp-1=runs/$tag-tsgrasp-1-cpu"
for m in noisy-tsgrasp-1 inflated-noisy-tsgrasp-1; do
    cp "$src/$m".{json,safetensors,md} "$weights/"
done
export OMP_NUM_THREADS=2
flags=(--data "$root/many-test" --scenes 100 --consistency.no-enabled --physics.top-k 1 --weights-dir "$weights"
       --methods "noisy-tsgrasp-1,inflated-noisy-tsgrasp-1,$tag-tsgrasp-1,$tag-tsgrasp-4")
out=reports/noisy-training/from-inflated
[ "$tag" = noisy2 ] || out=$out/$tag
tsgrasp evaluate "${flags[@]}" --out "$out/clean"
tsgrasp evaluate "${flags[@]}" --sensor underwater-stereo --out "$out/underwater"
