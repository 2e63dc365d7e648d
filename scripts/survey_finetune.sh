#!/usr/bin/env bash
# Issue 32: does the survey labeller's task-5 data move the ForceU-VLA's task 5 in closed loop?
# The cheapest experiment (docs/vla.md, "Fine-tuning the shipped model on survey labels"): data on training-pool
# subjects only, token caching with the shipped model's frozen encoders, a fine-tune from the shipped weights.
# Every stage resumes (collect from its staging files, caching from its last batch, training with --resume).
#
#   bash scripts/survey_finetune.sh data|data2|cache|train  (from a clean worktree of HEAD; MAIN=/work/main by default)
#   bash scripts/survey_finetune.sh paired                   (from a clean worktree of 33c1bb0, PYTHONPATH=it: the
#       shipped model's stratified selection record was made there; the candidate runs there on chosen episodes)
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
# A second batch of each: survey demonstrations on 28 of 65-99 (none in data/survey-train), learner episodes on 16 more.
S5=104-127
L5=128-143
S5B=65-68,70-72,74-77,79-82,84-87,89-92,94-97,99
L5B=27,28,30,35,40,41,43,44,49,51,52,53,54,56,57,58
# (data2's learner batch was stopped after 2 of its 16 episodes when the machine's load rose, 2026-12-25 00:44, and
#  is not trained on; the same command resumes it)
ROOTS=("$MAIN/data/s32-markov-t14" "$MAIN/data/survey-train" "$MAIN/data/s32-survey-t5" "$MAIN/data/s32-survey-t5b"
       "$MAIN/data/lf-survey-train" "$MAIN/data/s32-lf-survey-t5")
ENC=$MAIN/runs/s32-enc
RUN=$MAIN/runs/s32-survey-ft
STEPS=${STEPS:-800}
SHARES=${SHARES:-}   # train: one weight per root, in ROOTS order

case "${1:-}" in
  data)
    cli collect --out "$MAIN/data/s32-markov-t14" --subjects $T14 --tasks 1-4 --repetitions 1 --workers 1 \
        --max-attempts 2 --no-progress
    cli collect --out "$MAIN/data/s32-survey-t5" --subjects $S5 --tasks 5 --repetitions 1 --workers 1 \
        --labeller expert-survey --max-duration 60 --max-attempts 1 --no-progress
    cli collect --out "$MAIN/data/s32-lf-survey-t5" --subjects $L5 --tasks 5 --repetitions 1 --workers 1 \
        --source "dagger:$CK?round=1&labeller=expert-survey" --max-duration 90 --max-attempts 1 --no-progress
    ;;
  data2)
    cli collect --out "$MAIN/data/s32-survey-t5b" --subjects $S5B --tasks 5 --repetitions 1 --workers 1 \
        --labeller expert-survey --max-duration 60 --max-attempts 1 --no-progress
    cli collect --out "$MAIN/data/s32-lf-survey-t5b" --subjects $L5B --tasks 5 --repetitions 1 --workers 1 \
        --source "dagger:$CK?round=1&labeller=expert-survey" --max-duration 90 --max-attempts 1 --no-progress
    ;;
  cache)
    cli train --config forceu-vla --data "${ROOTS[@]}" --encoders "$ENC" --encoders-from $CK --prepare-only \
        --threads 1 --no-progress
    ;;
  train)
    [ -n "$SHARES" ] || { echo "set SHARES, one weight per root" >&2; exit 2; }
    resume=(); [ -d "$RUN/checkpoints" ] && resume=(--resume)
    cli train --config forceu-vla --data "${ROOTS[@]}" --encoders "$ENC" --init-from $CK --out "$RUN" \
        --steps "$STEPS" --batch-size 64 --warmup-steps 100 --ema-decay 0.99 --data-shares "$SHARES" \
        --save-every 200 --threads 1 --no-progress "${resume[@]}"
    ;;
  paired)
    REC=$MAIN/docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json
    OUT=$MAIN/out/s32-survey-ft
    pair() { FORCEU_TICK=python "${T[@]}" nice -n 10 "$PY" "$MAIN/scripts/survey_finetune_paired.py" "$1" \
        --record "$REC" --record-code 33c1bb0 --indices "$2" --out "$OUT/$3"; }
    # the record reproduces on this tree (two short task-5 successes of the shipped model)
    pair vla:$CK 48,54 shipped-check.jsonl
    # the candidate: the first 30 task-5 episodes, the first 20 of tasks 1-4, then the other 37 task-5 episodes
    pair "vla:$RUN/checkpoints/$(printf %08d "$STEPS")" \
        0-87:3,1,2,4,5,7,8,10,11,13,14,16,17,19,20,22,23,25,26,28,29,90-198:3 paired.jsonl
    ;;
  paired200)  # then the layout's other tasks 1-4 episodes, in order: the whole 200 (what is finished is skipped)
    REC=$MAIN/docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json
    FORCEU_TICK=python "${T[@]}" nice -n 10 "$PY" "$MAIN/scripts/survey_finetune_paired.py" \
        "vla:$RUN/checkpoints/$(printf %08d "$STEPS")" --record "$REC" --record-code 33c1bb0 --indices 0-199 \
        --out "$MAIN/out/s32-survey-ft/paired.jsonl"
    ;;
  *) echo "usage: $0 data|data2|cache|train|paired|paired200" >&2; exit 2 ;;
esac
