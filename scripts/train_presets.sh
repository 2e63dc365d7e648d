#!/usr/bin/env bash
# Train VLA presets with the shared recipe (docs/vla.md "Recipe"), one after the other, one torch thread each.
# Usage: scripts/train_presets.sh DATA ENCODERS RUNS STEPS PRESET [PRESET ...]
# Run two of these side by side on a 2-core machine (two lanes); each run is resumable (re-run the same command).
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="$1"; ENC="$2"; RUNS="$3"; STEPS="$4"; shift 4
FORCEU="${FORCEU:-.venv/bin/forceu}"
for preset in "$@"; do
    out="$RUNS/$preset"
    if [ -f "$out/summary.json" ]; then echo "$preset: done"; continue; fi
    resume=(--config "$preset")
    if [ -d "$out/checkpoints" ]; then resume=(--resume); fi
    /usr/bin/time -f "$preset wall %e s" "$FORCEU" train "${resume[@]}" --data "$DATA" --encoders "$ENC" \
        --pretrain-encoders --steps "$STEPS" --batch-size 64 --lr 3e-4 --warmup-steps 200 \
        --save-every $((STEPS / 2)) --validate 10 --threads 1 --no-progress --out "$out"
done
