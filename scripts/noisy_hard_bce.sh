#!/usr/bin/env bash
# Issue 13, reports/noisy-training/hard-bce: the loss chosen for the clean models (keep the hardest quarter of the BCE
# terms, reports/loss-balance/notes.md) trained into the noisy pair, which still had the paper's averaged BCE. Both
# shipped noisy models are continued on noisy depth (--sensor random: clean, structured-light or underwater-stereo in
# equal shares per example) with --bce-top-fraction 0.25, Adam lr 1e-4, 50-step warm-up, one thread each, side by
# side, same wall time; TSGrasp-4-noisy continues as the 4-D net it is (no new inflation).
# Rule, fixed before any number was read: a continued model replaces its shipped predecessor if its validation AP
# under the underwater-stereo model (big-train's held-out objects, 100 frames) is at least the predecessor's; the
# test sets are read once, after that choice, by the second half (TEST=1): many-test clean, underwater-stereo and
# structured-light with physics top-1, and the deciding large-test (400 scenes) underwater-stereo and clean.
#   bash scripts/noisy_hard_bce.sh [DATA_ROOT] [MINUTES]        # train + validation (a rerun resumes)
#   TRAIN=0 TEST=1 bash scripts/noisy_hard_bce.sh [DATA_ROOT]    # the one test evaluation
set -euo pipefail
export TAG=nhb OUT=reports/noisy-training/hard-bce ARMS="t4 t1" MADE_BY=noisy_hard_bce.sh
export FEW="" SENSORS="none underwater-stereo structured-light" LARGE_SENSORS="underwater-stereo none"  # every test report with all four models
exec bash "$(dirname "$0")/noisy_continue.sh" "${1:-data}" "${2:-50}"
