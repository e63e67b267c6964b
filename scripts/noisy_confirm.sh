#!/usr/bin/env bash
# Issue 13, reports/noisy-training/from-inflated/confirm: the result of scripts/noisy_from_inflated.sh on test
# scenes nothing of this line of experiments has seen. That experiment's design (both arms from the inflated
# noisy TSGrasp-1) followed a control evaluated on the 147-object test set, so its answer is checked here on a
# fresh test set drawn like it, the same four models evaluated once, clean and through the underwater-stereo
# sensor model. SET picks the test set: `confirm` (seed 31: 100 scenes of a new 1 500-object library, ~148
# test shapes) or `large` (seed 41: 400 scenes of a new 3 000-object library, ~300 test shapes), made because
# on `confirm` the difference in lost share was ~0.5 points with an interval four times as wide; it was fixed
# as the deciding set before any model was evaluated on it. AP only: the physics judge would first decompose
# every new object with CoACD (one took ~20 s of CPU here), and AP is what the issue asks about.
#   bash scripts/noisy_confirm.sh [DATA_ROOT] [TAG] [SET]   (TAG: that script's, default noisy2)
set -euo pipefail
root=${1:-data/big-library}
tag=${2:-noisy2}
set_name=${3:-confirm}
case $set_name in
    confirm) scenes=100 seed=31 objects=1500 ;;
    large) scenes=400 seed=41 objects=3000 ;;
    *) echo "SET must be confirm or large, got '$set_name'" >&2; exit 2 ;;
esac
test_set=$root/$set_name-test
weights=runs/$tag-weights
[ -f "$weights/$tag-tsgrasp-4.safetensors" ] || { echo "needs $weights from scripts/noisy_from_inflated.sh" >&2; exit 1; }
export OMP_NUM_THREADS=1
[ -f "$test_set/meta.json" ] || tsgrasp generate --out "$test_set" --scenes "$scenes" --frames 4 \
    --trajectories-per-scene 1 --split-fractions 0 0 1 --seed "$seed" --workers 2 --library.n-objects "$objects"
export OMP_NUM_THREADS=2
flags=(--data "$test_set" --scenes "$scenes" --consistency.no-enabled --physics.no-enabled --weights-dir "$weights"
       --methods "noisy-tsgrasp-1,inflated-noisy-tsgrasp-1,$tag-tsgrasp-1,$tag-tsgrasp-4")
out=reports/noisy-training/from-inflated
[ "$tag" = noisy2 ] || out=$out/$tag
out=$out/$set_name
tsgrasp evaluate "${flags[@]}" --out "$out/clean"
tsgrasp evaluate "${flags[@]}" --sensor underwater-stereo --out "$out/underwater"
