#!/usr/bin/env bash
# reports/width-decoding: the shipped TSGrasp-4 and TSGrasp-1 with widths read as bin upper edges (default) or
# bin centres (the old read-out), executed with the fingers opened to the prediction (+1 cm).
#   bash scripts/width_decoding.sh TEST_DIR
set -euo pipefail
test=$1
weights=runs/width-weights
mkdir -p "$weights"
python - "$weights" <<'PY'
import json, shutil, sys
from pathlib import Path
from tsgrasp.model.pretrained import WEIGHTS_DIR
out = Path(sys.argv[1])
for name in ("tsgrasp-4", "tsgrasp-1"):
    for decode in ("upper", "centre"):
        meta = json.loads((WEIGHTS_DIR / f"{name}.json").read_text())
        meta["model_config"]["heads"]["width_decode"] = decode
        (out / f"{name}-{decode}.json").write_text(json.dumps(meta))
        shutil.copy(WEIGHTS_DIR / f"{name}.safetensors", out / f"{name}-{decode}.safetensors")
PY
OMP_NUM_THREADS=1 tsgrasp evaluate --data "$test" --weights-dir "$weights" \
    --methods tsgrasp-4-upper,tsgrasp-4-centre,tsgrasp-1-upper,tsgrasp-1-centre --out reports/width-decoding \
    --scenes 100 --consistency.no-enabled --physics.opening predicted --physics.top-k 1 5
