#!/usr/bin/env bash
# How the shipped CPU weights were made: one generated data set, three runs with the same wall-time budget,
# run side by side on the same machine (each run limited to one thread), then exported to src/tsgrasp/weights.
#   bash scripts/train_shipped.sh [DATA_DIR] [MINUTES]
set -euo pipefail
data=${1:-data/train}
minutes=${2:-55}
[ -d "$data/shards" ] || tsgrasp generate --out "$data" --scenes 400 --workers 2 --seed 0
export OMP_NUM_THREADS=1
for preset in tsgrasp-4-cpu tsgrasp-1-cpu cgn-cpu; do
    nohup tsgrasp train --data "$data" --preset "$preset" --out "runs/$preset" --max-minutes "$minutes" \
        --checkpoint-every 100 --val-examples 32 > "runs/$preset.log" 2>&1 &
done
wait
python scripts/export_shipped.py
