#!/usr/bin/env bash
# Issue 13, reports/still-window: what the older frames of the window give the shipped 4-frame models at test time.
# Each TSGrasp-4 is scored on its real window and on the newest frame repeated four times (NAME@still: same points,
# same weights), beside TSGrasp-1: the clean models on clean depth and the noisy-trained ones through the
# underwater-stereo model, on many-test (100 scenes) and on the deciding large-test (400 scenes). One thread (the
# other core may be training); no physics, no consistency.
#   bash scripts/still_window.sh [DATA_ROOT] [OUT]
set -euo pipefail
root=${1:-data}
out=${2:-reports/still-window}
export OMP_NUM_THREADS=1
for set in many large; do
    common=(--data "$root/$set-test" --scenes "$([ $set = many ] && echo 100 || echo 400)" --consistency.no-enabled
            --physics.no-enabled --threads 1)
    name=$([ $set = many ] && echo "" || echo "large-")
    tsgrasp evaluate "${common[@]}" --methods tsgrasp-4,tsgrasp-4@still,tsgrasp-1 --out "$out/${name}clean"
    tsgrasp evaluate "${common[@]}" --methods tsgrasp-4-noisy,tsgrasp-4-noisy@still,tsgrasp-1-noisy \
        --sensor underwater-stereo --out "$out/${name}underwater"
done
