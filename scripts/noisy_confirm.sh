#!/usr/bin/env bash
# Issue 13, reports/noisy-training/from-inflated/confirm: the result of scripts/noisy_from_inflated.sh on test
# scenes nothing of this line of experiments has seen. That experiment's design (both arms from the inflated
# noisy TSGrasp-1) followed a control evaluated on the 147-object test set, so its answer is checked here on a
# fresh test set drawn like it (another seed: 100 scenes of a new 1 500-object procedural library), the same
# four models evaluated once, clean and through the underwater-stereo sensor model. AP only: the physics
# judge would first decompose 148 new objects with CoACD (one took ~20 s of CPU here), and AP is what the
# issue asks about.
#   bash scripts/noisy_confirm.sh [DATA_ROOT] [TAG]   (TAG: that script's, default noisy2)
set -euo pipefail
root=${1:-data/big-library}
tag=${2:-noisy2}
test_set=$root/confirm-test
weights=runs/$tag-weights
[ -f "$weights/$tag-tsgrasp-4.safetensors" ] || { echo "needs $weights from scripts/noisy_from_inflated.sh" >&2; exit 1; }
export OMP_NUM_THREADS=1
[ -f "$test_set/meta.json" ] || tsgrasp generate --out "$test_set" --scenes 100 --frames 4 --trajectories-per-scene 1 \
    --split-fractions 0 0 1 --seed 31 --workers 2 --library.n-objects 1500
export OMP_NUM_THREADS=2
flags=(--data "$test_set" --scenes 100 --consistency.no-enabled --physics.no-enabled --weights-dir "$weights"
       --methods "noisy-tsgrasp-1,inflated-noisy-tsgrasp-1,$tag-tsgrasp-1,$tag-tsgrasp-4")
out=reports/noisy-training/from-inflated/confirm
[ "$tag" = noisy2 ] || out=reports/noisy-training/from-inflated/$tag/confirm
tsgrasp evaluate "${flags[@]}" --out "$out/clean"
tsgrasp evaluate "${flags[@]}" --sensor underwater-stereo --out "$out/underwater"
