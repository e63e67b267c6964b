#!/usr/bin/env bash
# Issue 13, reports/wrist-fingers: a wrist camera's newest frame lacks what its older frames saw. A camera on the
# gripper approaches its target (the `robot` distribution's wrist trajectories, 0.8 → 0.3 m) and the fingers hide a
# fixed region at the bottom of every image (`--sensor wrist-fingers`); as the camera closes in, the scene grows in
# the image and slides under the fingers, so the older frames of the window saw what the newest cannot. This is a
# change of test distribution from the paper's distant orbits, declared as such. The shipped models are trained on
# paper orbits, so every arm first continues from its shipped model on robot-distribution data seen through the
# fingers: same wall time, one thread each, side by side, Adam lr 1e-4 with a 50-step warm-up (the clean5-7 recipe),
# fixed before any evaluation of the continued models. Each is then evaluated once through the fingers (AP, coverage,
# physics top-1) and once on the same frames without them.
#   bash scripts/wrist_fingers.sh [DATA_ROOT] [MINUTES] [TAG]
# DATA_ROOT holds robot-train (`tsgrasp generate --distribution robot --scenes 1000 --seed 61 --library.seed 5
# --library.n-objects 2000`, big-train's objects) and robot-test (`--distribution robot --scenes 100
# --trajectories-per-scene 1 --split-fractions 0 0 1 --library.n-objects 1500 --seed 51`). A rerun resumes.
# ARMS (preset:from[:export-name], default the three shipped models) and FROM_DIR (where the `from` records are,
# default the shipped weights) start arms elsewhere: wrist2 started TSGrasp-1 and an inflated TSGrasp-4 from
# wrist1's TSGrasp-1, ARMS="tsgrasp-1-cpu:wrist1-tsgrasp-1:tsgrasp-1 tsgrasp-4-cpu:wrist1-tsgrasp-1:tsgrasp-4"
# FROM_DIR=runs/wrist1-weights.
set -euo pipefail
root=${1:-data}
minutes=${2:-55}
tag=${3:-wrist1}
arms=${ARMS:-tsgrasp-1-cpu:tsgrasp-1 tsgrasp-4-cpu:tsgrasp-4 cgn-cpu:contact-graspnet}
from_dir=${FROM_DIR:-src/tsgrasp/weights}
init=runs/$tag-init
mkdir -p "$init"
for arm in $arms; do  # the starting weights as they are now, so a rerun starts from the same files
    rest=${arm#*:} from=${rest%%:*}
    for ext in json safetensors md; do [ -f "$init/$from.$ext" ] || cp "$from_dir/$from.$ext" "$init/"; done
done
export OMP_NUM_THREADS=1
exports=() methods=""
for arm in $arms; do
    preset=${arm%%:*} rest=${arm#*:}
    from=${rest%%:*} name=${rest#*:}  # without a third field, name is from
    run=runs/$tag-$preset
    flags=(--data "$root/robot-train" --sensor wrist-fingers --preset "$preset" --init-from "$from"
           --init-weights-dir "$init" --out "$run" --checkpoint-every 100 --val-examples 32 --lr 0.0001
           --warmup-steps 50 --num-workers 0 --max-minutes "$minutes")
    [ -d "$run/checkpoints" ] && flags+=(--resume)
    [ "${TRAIN:-1}" = 0 ] || tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
    exports+=(--run "$tag-$name=$run")
    methods+=,$tag-$name
done
wait
weights=runs/$tag-weights
mkdir -p "$weights"
python scripts/export_shipped.py --data "$root/robot-train" --weights-dir "$weights" \
    --made-by '`scripts/wrist_fingers.sh` makes it' "${exports[@]}"
export OMP_NUM_THREADS=2
common=(--data "$root/robot-test" --scenes 100 --consistency.no-enabled --physics.top-k 1 --weights-dir "$weights"
        --methods "${methods#,}")
tsgrasp evaluate "${common[@]}" --sensor wrist-fingers --out "reports/wrist-fingers/$tag/fingers"
tsgrasp evaluate "${common[@]}" --out "reports/wrist-fingers/$tag/clean"
