#!/usr/bin/env bash
# Issue 32: does the survey labeller's task-5 data move the ForceU-VLA's task 5 in closed loop?
# The cheapest experiment (docs/vla.md, "Fine-tuning the shipped model on survey labels"): data on training-pool
# subjects only, token caching with the shipped model's frozen encoders, a fine-tune from the shipped weights.
# Every stage resumes (collect from its staging files, caching from its last batch, training with --resume).
#
#   bash scripts/survey_finetune.sh data|cache|train      (from a clean worktree; MAIN=/work/main by default)
set -euo pipefail
MAIN=${MAIN:-/work/main}
PY=${PY:-$MAIN/.venv/bin/python}
CK=checkpoints/forceu-vla+pool-dagger
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
T=(/usr/bin/time -f "%e s wall, %U user %S sys, %M kB peak")
cli() { "${T[@]}" nice -n 10 "$PY" -m scenarios.cli "$@"; }

# Tasks 1-4: Markov demonstrations (the labels the shipped model was trained on) so the fine-tune keeps them.
T14=0,4,8,21,28,35,41,49,53,58,63,68,73,78,83,88,93,98,106,116
# Task 5: survey demonstrations on 24 training subjects not in data/survey-train, and the shipped learner's own
# 90 s episodes on 16 more, every visited state labelled by the survey labeller (a DAgger round in miniature).
S5=104-127
L5=128-143
ROOTS=("$MAIN/data/s32-markov-t14" "$MAIN/data/survey-train" "$MAIN/data/s32-survey-t5"
       "$MAIN/data/lf-survey-train" "$MAIN/data/s32-lf-survey-t5")
ENC=$MAIN/runs/s32-enc
RUN=$MAIN/runs/s32-survey-ft
STEPS=${STEPS:-800}
SHARES=${SHARES:-0.35,0.17,0.13,0.15,0.20}

case "${1:-}" in
  data)
    cli collect --out "$MAIN/data/s32-markov-t14" --subjects $T14 --tasks 1-4 --repetitions 1 --workers 1 \
        --max-attempts 2 --no-progress
    cli collect --out "$MAIN/data/s32-survey-t5" --subjects $S5 --tasks 5 --repetitions 1 --workers 1 \
        --labeller expert-survey --max-duration 60 --max-attempts 1 --no-progress
    cli collect --out "$MAIN/data/s32-lf-survey-t5" --subjects $L5 --tasks 5 --repetitions 1 --workers 1 \
        --source "dagger:$CK?round=1&labeller=expert-survey" --max-duration 90 --max-attempts 1 --no-progress
    ;;
  cache)
    cli train --config forceu-vla --data "${ROOTS[@]}" --encoders "$ENC" --encoders-from $CK --prepare-only \
        --threads 1 --no-progress
    ;;
  train)
    resume=(); [ -d "$RUN/checkpoints" ] && resume=(--resume)
    cli train --config forceu-vla --data "${ROOTS[@]}" --encoders "$ENC" --init-from $CK --out "$RUN" \
        --steps "$STEPS" --batch-size 64 --warmup-steps 100 --ema-decay 0.99 --data-shares "$SHARES" \
        --save-every 200 --threads 1 --no-progress "${resume[@]}"
    ;;
  *) echo "usage: $0 data|cache|train" >&2; exit 2 ;;
esac
