#!/usr/bin/env bash
# Issue 32: the view input (VLAConfig.view_input, vla/view_input.py) in the same fine-tune as
# scripts/survey_hold.sh (the same seven roots, shares, steps and seed; docs/vla.md, "The view score as an input").
#
#   bash scripts/view_input.sh data|train      (from a clean worktree of the commit; MAIN=/work/main default)
#   bash scripts/view_input.sh check|probe|paired|paired200  (from a worktree of 33c1bb0 with the vla/ patch applied: the record's
#                                                 tree; survey_finetune_paired.py --allow-dirty, the patch named)
set -euo pipefail
MAIN=${MAIN:-/work/main}
PY=${PY:-$MAIN/.venv/bin/python}
HERE=$(cd "$(dirname "$0")" && pwd)
CK=checkpoints/forceu-vla+pool-dagger
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
T=(/usr/bin/time -f "%e s wall, %U user %S sys, %M kB peak")
D=$MAIN/data
ROOTS=("$D/s32-markov-t14" "$D/s32h-mask-survey-train" "$D/s32h-mask-s32-survey-t5" "$D/s32h-mask-s32-survey-t5b"
       "$D/s32h-survey-changed" "$D/s32h-lf-survey-train" "$D/s32h-lf-survey-t5")
SHARES=0.2915,0.1695,0.0689,0.1154,0.0147,0.0997,0.2404  # survey_hold.sh shares (docs/results/survey-hold)
ENC=$MAIN/runs/s32-enc
VIEWS=$MAIN/runs/view-input-enc
RUN=$MAIN/runs/view-input-ft
STEPS=${STEPS:-800}
case "${1:-}" in
  data)  # the seven roots' view numbers from their token caches (AVX2 kernels pinned by the script)
    "${T[@]}" nice -n 10 "$PY" "$HERE/view_input_data.py" "${ROOTS[@]}" --encoders "$ENC" --out "$VIEWS"
    ;;
  train)
    resume=(); [ -d "$RUN/checkpoints" ] && resume=(--resume)
    "${T[@]}" nice -n 10 "$PY" "$HERE/view_input_train.py" --data "${ROOTS[@]}" --encoders "$ENC" --views "$VIEWS" \
        --init-from $CK --out "$RUN" --steps "$STEPS" --batch-size 64 --warmup-steps 100 --ema-decay 0.99 \
        --data-shares "$SHARES" --save-every 200 --threads 1 "${resume[@]}"
    ;;
  check|probe|paired|paired200)  # check: the shipped model's episodes 48 and 54 on the patched tree (the record's
    # figures to the last digit?); paired: task 5's 67 episodes of the stratified layout; paired200: then the other 133
    REC=$MAIN/docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json
    policy="vla:$RUN/checkpoints/$(printf %08d "$STEPS")" out=$MAIN/out/view-input-ft/paired-avx2.jsonl
    idx=0-198:3; [ "$1" = paired200 ] && idx=0-198:3,0-199
    [ "$1" = check ] && { policy="vla:$CK"; idx=48,54; out=$MAIN/out/view-input-ft/shipped-check-avx2.jsonl; }
    . "$HERE/avx2_kernels.sh"
    if [ "$1" = probe ]; then  # the view model's numbers and slides per chunk on three of its losses
      FORCEU_TICK=python "${T[@]}" nice -n 10 "$PY" "$HERE/view_input_probe.py" "$policy" --indices 66,69,183 \
          --out "$MAIN/out/view-input-ft/probe"
      exit 0
    fi
    FORCEU_TICK=python "${T[@]}" nice -n 10 "$PY" "$HERE/survey_finetune_paired.py" "$policy" --record "$REC" \
        --record-code 33c1bb0 --indices "$idx" --allow-dirty --out "$out"
    ;;
  *) echo "usage: $0 data|train|check|probe|paired|paired200" >&2; exit 2 ;;
esac
