#!/usr/bin/env bash
# Round 2 of the noisy trio (notes.md): train 60 min each side by side + validation, then the one test evaluation.
set -euo pipefail
export TAG=r2 OUT=reports/noisy-training/round2
bash scripts/noisy_continue.sh "${1:-/work/data}" 60
TRAIN=0 TEST=1 SENSORS="underwater-stereo none" LARGE_SENSORS="underwater-stereo none" \
    bash scripts/noisy_continue.sh "${1:-/work/data}"
