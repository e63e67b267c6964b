# Sourced by the side-by-side training rounds (scripts/noisy_continue.sh, scripts/frame_dropout.sh).
# train_arm RUN FLAG...: `tsgrasp train FLAG... --out RUN` in the background, logged to RUN.log, resuming a run
# that already has checkpoints.
train_arm() {
    local run=$1
    shift
    local flags=("$@" --out "$run")
    [ -d "$run/checkpoints" ] && flags+=(--resume)
    tsgrasp train "${flags[@]}" >> "$run.log" 2>&1 &
}
# export_arms ROOT WEIGHTS TAG MADE_BY ARM...: wait for the trainers, then export each runs/TAG-ARM as TAG-ARM into
# WEIGHTS (scripts/export_shipped.py, temperature fitted on ROOT/big-train's validation split).
export_arms() {
    local root=$1 weights=$2 tag=$3 made_by=$4 a
    shift 4
    wait
    local runs=()
    for a in "$@"; do runs+=(--run "$tag-$a=runs/$tag-$a"); done
    python scripts/export_shipped.py --data "$root/big-train" --weights-dir "$weights" --made-by "$made_by" "${runs[@]}"
}
# keep_shipped WEIGHTS MODEL...: copy each shipped model into WEIGHTS as shipped-MODEL, once: the copies outlive a
# round that ships its arms, after which src/tsgrasp/weights holds the arms instead of the models they replaced.
keep_shipped() {
    local weights=$1 m ext
    shift
    mkdir -p "$weights"
    for m in "$@"; do
        for ext in json safetensors md; do
            [ -f "$weights/shipped-$m.$ext" ] || cp "src/tsgrasp/weights/$m.$ext" "$weights/shipped-$m.$ext"
        done
    done
}
