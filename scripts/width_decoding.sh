#!/usr/bin/env bash
# reports/width-decoding: shipped models with their widths read each way (HeadConfig.width_decode), executed
# with the fingers opened to the prediction (+1 cm). A decode is upper, centre, or qNN (width_decode="quantile"
# with width_quantile 0.NN: the upper edge of the first bin whose cumulative probability reaches it).
#   bash scripts/width_decoding.sh TEST_DIR [OUT] [DECODES] [MODELS] [-- evaluate flags ...]
# Defaults: OUT reports/width-decoding, DECODES "upper centre", MODELS "tsgrasp-4 tsgrasp-1", and the physics
# judge at top-1 and top-5 (the report of 2026-12-15). Flags after -- replace the physics flags, e.g.
# `-- --physics.no-enabled` to read only the widths (the AP is the same for every decode).
set -euo pipefail
test=$1 out=${2:-reports/width-decoding} decodes=${3:-upper centre} models=${4:-tsgrasp-4 tsgrasp-1}
shift $(( $# < 4 ? $# : 4 ))
[ "${1:-}" = -- ] && shift
flags=("$@")
[ ${#flags[@]} -gt 0 ] || flags=(--physics.opening predicted --physics.top-k 1 5)
weights=runs/width-weights
mkdir -p "$weights"
methods=$(python - "$weights" "$decodes" "$models" <<'PY'
import json, shutil, sys
from pathlib import Path
from tsgrasp.model.pretrained import WEIGHTS_DIR
out, decodes, models = Path(sys.argv[1]), sys.argv[2].split(), sys.argv[3].split()
names = []
for name in models:
    for decode in decodes:
        meta = json.loads((WEIGHTS_DIR / f"{name}.json").read_text())
        heads = meta["model_config"]["heads"]
        if decode.startswith("q"):
            heads["width_decode"], heads["width_quantile"] = "quantile", float("0." + decode[1:])
        else:
            heads["width_decode"] = decode
        (out / f"{name}-{decode}.json").write_text(json.dumps(meta))
        shutil.copy(WEIGHTS_DIR / f"{name}.safetensors", out / f"{name}-{decode}.safetensors")
        names.append(f"{name}-{decode}")
print(",".join(names))
PY
)
OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} tsgrasp evaluate --data "$test" --weights-dir "$weights" --methods "$methods" \
    --out "$out" --scenes 100 --consistency.no-enabled "${flags[@]}"
