#!/usr/bin/env bash
# Issue 13, reports/density: the shipped clean trio at fewer points per frame than it was trained on (12 000).
# Two evaluation streams side by side at one thread each (their times are not speed measurements):
# many-test at 12 000 / 6 000 / 3 000 / 1 500 points per frame with physics top-1, and the deciding large-test
# at 12 000 and 3 000, AP only. Rules in reports/density/notes.md.
#   bash scripts/density.sh [DATA_ROOT] [OUT]
set -euo pipefail
root=${1:-data}
out=${2:-reports/density}
export OMP_NUM_THREADS=1
methods=tsgrasp-4,tsgrasp-1,contact-graspnet
many() {
    for n in 12000 6000 3000 1500; do
        tsgrasp evaluate --data "$root/many-test" --scenes 100 --consistency.no-enabled --threads 1 \
            --physics.top-k 1 --points-per-frame "$n" --methods "$methods" --out "$out/many-$n"
    done
}
large() {
    for n in 12000 3000; do
        tsgrasp evaluate --data "$root/large-test" --scenes 400 --consistency.no-enabled --physics.no-enabled \
            --threads 1 --points-per-frame "$n" --methods "$methods" --out "$out/large-$n"
    done
}
mkdir -p runs
many > runs/density-many.log 2>&1 &
large > runs/density-large.log 2>&1 &
wait
