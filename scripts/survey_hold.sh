#!/usr/bin/env bash
# Issue 32: the survey labeller that holds wherever the view is acceptable (expert-survey?hold_at=acceptable),
# in the same fine-tune as scripts/survey_finetune.sh (docs/vla.md, "A survey labeller that holds").
# The same training-pool entries and seeds as that fine-tune's roots, re-collected with the new labeller:
#   * task-5 survey demonstrations (the labeller acts: its trajectory changes where it now holds);
#   * the shipped learner's 90 s episodes labelled by it (the learner acts: its states should be bit-identical to
#     the old roots', scripts/survey_relabel_cache.py checks that and reuses their cached tokens).
# Tasks 1-4 (data/s32-markov-t14) are unchanged. Every stage resumes.
#
#   bash scripts/survey_hold.sh data|cache|train   (from a clean worktree of HEAD; MAIN=/work/main by default)
#   bash scripts/survey_hold.sh paired             (from a clean worktree of 33c1bb0, as survey_finetune.sh paired)
set -euo pipefail
MAIN=${MAIN:-/work/main}
PY=${PY:-$MAIN/.venv/bin/python}
CK=checkpoints/forceu-vla+pool-dagger
LAB='expert-survey?hold_at=acceptable'
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
T=(/usr/bin/time -f "%e s wall, %U user %S sys, %M kB peak")
cli() { "${T[@]}" nice -n 10 "$PY" -m scenarios.cli "$@"; }
D=$MAIN/data
# the subjects of data/survey-train, data/s32-survey-t5, data/s32-survey-t5b, data/lf-survey-train,
# data/s32-lf-survey-t5 (their manifests' plans)
S0=0-9,20-27,29,31-34,36-39,42,45-48,50,55,62,64
S5=104-127
S5B=65-68,70-72,74-77,79-82,84-87,89-92,94-97,99
L0=0-4,6,7,9,22,24-26
L5=128-143
ROOTS=("$D/s32-markov-t14" "$D/s32h-survey-train" "$D/s32h-survey-t5" "$D/s32h-survey-t5b"
       "$D/s32h-lf-survey-train" "$D/s32h-lf-survey-t5")
ENC=$MAIN/runs/s32-enc
RUN=$MAIN/runs/s32h-ft
STEPS=${STEPS:-800}
SHARES=${SHARES:-}   # train: one weight per root, in ROOTS order

demo() { cli collect --out "$D/$1" --subjects "$2" --tasks 5 --repetitions 1 --workers 1 --labeller "$LAB" \
    --max-duration 60 --max-attempts 1 --no-progress; }
learner() { cli collect --out "$D/$1" --subjects "$2" --tasks 5 --repetitions 1 --workers 1 \
    --source "dagger:$CK?round=1&labeller=expert-survey&hold_at=acceptable" --max-duration 90 --max-attempts 1 \
    --no-progress; }
case "${1:-}" in
  data)
    learner s32h-lf-survey-train $L0  # first: are the learner's states bit-identical to the old root's?
    demo s32h-survey-train $S0; demo s32h-survey-t5 $S5; demo s32h-survey-t5b $S5B
    learner s32h-lf-survey-t5 $L5
    ;;
  cache)  # the learner roots' tokens from the old roots' cache (states checked equal), then the new demonstrations
    for pair in lf-survey-train:s32h-lf-survey-train s32-lf-survey-t5:s32h-lf-survey-t5; do
      "${T[@]}" nice -n 10 "$PY" "$MAIN/scripts/survey_relabel_cache.py" "$D/${pair%%:*}" "$D/${pair##*:}" \
          --encoders "$ENC"
    done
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
  paired|paired200)  # task 5's 67 episodes of the stratified layout; paired200: then the other 133, in order
    REC=$MAIN/docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json
    idx=0-198:3; [ "$1" = paired200 ] && idx=0-198:3,0-199
    export OPENBLAS_CORETYPE=Haswell ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 DNNL_MAX_CPU_ISA=AVX2 \
        NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL"
    FORCEU_TICK=python "${T[@]}" nice -n 10 "$PY" "$MAIN/scripts/survey_finetune_paired.py" \
        "vla:$RUN/checkpoints/$(printf %08d "$STEPS")" --record "$REC" --record-code 33c1bb0 --indices "$idx" \
        --out "$MAIN/out/s32h-ft/paired-avx2.jsonl"
    ;;
  *) echo "usage: $0 data|cache|train|paired|paired200" >&2; exit 2 ;;
esac
