#!/usr/bin/env bash
# Issue 32: a DAgger round from the view-input candidate (runs/view-input-ft/checkpoints/00000800,
# VLAConfig.view_input on; docs/results/view-input) on its own drift, labelled by expert-survey?hold_at=acceptable,
# aggregated with the seven roots it was trained on (docs/vla.md, "A DAgger round from the view-input candidate").
#
#   bash scripts/view_input_dagger.sh data|cache|views|train   (from a clean worktree of the commit; MAIN=/work/main)
#   bash scripts/view_input_dagger.sh check|paired|paired200   (from a worktree of 33c1bb0 with the vla/ patch of
#       384dbbc applied, as scripts/view_input.sh check|paired: the shipped model's selection record's tree)
set -euo pipefail
MAIN=${MAIN:-/work/main}
PY=${PY:-$MAIN/.venv/bin/python}
HERE=$(cd "$(dirname "$0")" && pwd)
CK=checkpoints/forceu-vla+pool-dagger
CAND=$MAIN/runs/view-input-ft/checkpoints/00000800   # the view-input candidate: the round's learner
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
T=(/usr/bin/time -f "%e s wall, %U user %S sys, %M kB peak")
cli() { "${T[@]}" nice -n 10 "$PY" -m scenarios.cli "$@"; }
D=$MAIN/data
# training-pool subjects in no data/lf-* root (those: 0-4, 6, 7, 9, 22, 24-26, 27, 28, 128-143)
SUBJ=${SUBJ:-144-153,5,8,20,21,23,30,35,40,41,43,44,49,51,52}
SUBJ2=${SUBJ2:-53,54,56,57,58,60,61,63,69,73}
NEW=$D/vid-lf-t5
NEW2=$D/vid-lf-t5b
ROOTS=("$D/s32-markov-t14" "$D/s32h-mask-survey-train" "$D/s32h-mask-s32-survey-t5" "$D/s32h-mask-s32-survey-t5b"
       "$D/s32h-survey-changed" "$D/s32h-lf-survey-train" "$D/s32h-lf-survey-t5" "$NEW" "$NEW2")
ENC=$MAIN/runs/s32-enc
VIEWS=$MAIN/runs/vid-views   # the seven roots' view numbers (copied from runs/view-input-enc) and the new root's
RUN=$MAIN/runs/vid-ft
STEPS=${STEPS:-800}
SHARES=${SHARES:-}
VIEW_LR=${VIEW_LR:-1}
case "${1:-}" in
  data)  # the candidate's own 90 s task-5 episodes (or until success), every state labelled with the hold label
    cli collect --out "$NEW" --subjects "$SUBJ" --tasks 5 --repetitions 1 --workers 1 \
        --source "dagger:$CAND?round=2&labeller=expert-survey&hold_at=acceptable" --max-duration 90 \
        --max-attempts 1 --no-progress
    ;;
  data2)  # a second batch on ten more such subjects (the first 24 were mostly short successes)
    cli collect --out "$NEW2" --subjects "$SUBJ2" --tasks 5 --repetitions 1 --workers 1 \
        --source "dagger:$CAND?round=2&labeller=expert-survey&hold_at=acceptable" --max-duration 90 \
        --max-attempts 1 --no-progress
    ;;
  cache)  # the new roots' tokens with the shipped encoders (runs/s32-enc's)
    cli train --config forceu-vla --data "$NEW" "$NEW2" --encoders "$ENC" --encoders-from $CK --prepare-only \
        --threads 1 --no-progress
    ;;
  views)  # the seven roots' view numbers as runs/view-input-enc has them, and the new roots'
    mkdir -p "$VIEWS" && cp -n "$MAIN"/runs/view-input-enc/view-*.npy "$VIEWS"/
    "${T[@]}" nice -n 10 "$PY" "$HERE/view_input_data.py" "$NEW" "$NEW2" --encoders "$ENC" --out "$VIEWS"
    ;;
  train)
    [ -n "$SHARES" ] || { echo "set SHARES, one weight per root (docs/results/view-input-dagger)" >&2; exit 2; }
    resume=(); [ -d "$RUN/checkpoints" ] && resume=(--resume)
    "${T[@]}" nice -n 10 "$PY" "$HERE/view_input_train.py" --data "${ROOTS[@]}" --encoders "$ENC" \
        --views "$VIEWS" --init-from "$CAND" --out "$RUN" --steps "$STEPS" --batch-size 64 --warmup-steps 100 \
        --ema-decay 0.99 --data-shares "$SHARES" --lr-scale "view_proj=$VIEW_LR" --save-every 200 --threads 1 \
        "${resume[@]}"
    ;;
  check|paired|paired200)  # check: the shipped model's 48 and 54 and the view-input candidate's 0 on the patched
    # tree (their records' figures to the last digit?); paired: task 5's 67 episodes; paired200: then the other 133
    REC=$MAIN/docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json
    OUT=$MAIN/out/vid-ft
    . "$HERE/avx2_kernels.sh"
    pair() { FORCEU_TICK=python "${T[@]}" nice -n 10 "$PY" "$HERE/survey_finetune_paired.py" "$1" --record "$REC" \
        --record-code 33c1bb0 --indices "$2" --allow-dirty --out "$3"; }
    if [ "$1" = check ]; then
      pair "vla:$CK" 48,54 "$OUT/shipped-check-avx2.jsonl"
      pair "vla:$CAND" 0 "$OUT/candidate-check-avx2.jsonl"
      exit 0
    fi
    idx=0-198:3; [ "$1" = paired200 ] && idx=0-198:3,0-199
    pair "vla:$RUN/checkpoints/$(printf %08d "$STEPS")" "$idx" "$OUT/paired-avx2.jsonl"
    ;;
  *) echo "usage: $0 data|data2|cache|views|train|check|paired|paired200" >&2; exit 2 ;;
esac
