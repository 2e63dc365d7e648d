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
NEW=$D/vid-lf-t5
ROOTS=("$D/s32-markov-t14" "$D/s32h-mask-survey-train" "$D/s32h-mask-s32-survey-t5" "$D/s32h-mask-s32-survey-t5b"
       "$D/s32h-survey-changed" "$D/s32h-lf-survey-train" "$D/s32h-lf-survey-t5" "$NEW")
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
  *) echo "usage: $0 data|cache|views|train|check|paired|paired200" >&2; exit 2 ;;
esac
