#!/usr/bin/env bash
# Issue 32: the survey labeller that holds wherever the view is acceptable (expert-survey?hold_at=acceptable),
# in the same fine-tune as scripts/survey_finetune.sh (docs/vla.md, "A survey labeller that holds").
# The same training-pool entries and seeds as that fine-tune's roots, re-collected with the new labeller:
#   * task-5 survey demonstrations (the labeller acts: its trajectory changes where it now holds);
#   * the shipped learner's 90 s episodes labelled by it (the learner acts: its states should be bit-identical to
#     the old roots', scripts/survey_relabel_cache.py checks that and reuses their cached tokens).
# Tasks 1-4 (data/s32-markov-t14) are unchanged. Every stage resumes.
# The demonstrations change on 13 of 88 episodes, each first where the new label holds (survey_relabel_cache.py
# --mask lists them): the old roots are used with those episodes out of the loss (no re-cache of 18k frames on a
# full disk), and the 13 are collected again on their own (`changed`), the only frames encoded anew.
# (data's full demonstration roots, data/s32h-survey-{train,t5,t5b}, are needed by cache's --mask only; they were
#  deleted after it, 2026-12-25, and data collects them again)
#
#   bash scripts/survey_hold.sh data|changed|cache|train   (from a clean worktree of HEAD; MAIN=/work/main default)
#   bash scripts/survey_hold.sh paired             (from a clean worktree of 33c1bb0, as survey_finetune.sh paired)
set -euo pipefail
MAIN=${MAIN:-/work/main}
PY=${PY:-$MAIN/.venv/bin/python}
HERE=$(cd "$(dirname "$0")" && pwd)  # this commit's scripts (paired runs them against the record's tree)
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
CHANGED=1,3,7,20,27,29,42,48,62,71,79,104,111  # the demonstrations the new labeller changes (--mask's subjects)
ROOTS=("$D/s32-markov-t14" "$D/s32h-mask-survey-train" "$D/s32h-mask-s32-survey-t5" "$D/s32h-mask-s32-survey-t5b"
       "$D/s32h-survey-changed" "$D/s32h-lf-survey-train" "$D/s32h-lf-survey-t5")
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
  changed)
    demo s32h-survey-changed $CHANGED
    ;;
  cache)  # the learner roots' tokens from the old roots' cache (states checked equal), the demonstrations masked,
          # then the 13 changed demonstrations encoded
    for pair in lf-survey-train:s32h-lf-survey-train s32-lf-survey-t5:s32h-lf-survey-t5; do
      "${T[@]}" nice -n 10 "$PY" "$HERE/survey_relabel_cache.py" "$D/${pair%%:*}" "$D/${pair##*:}" \
          --encoders "$ENC"
    done
    for r in survey-train:s32h-survey-train s32-survey-t5:s32h-survey-t5 s32-survey-t5b:s32h-survey-t5b; do
      "${T[@]}" nice -n 10 "$PY" "$HERE/survey_relabel_cache.py" "$D/${r%%:*}" "$D/${r##*:}" \
          --encoders "$ENC" --mask "$D/s32h-mask-${r%%:*}"
    done
    cli train --config forceu-vla --data "${ROOTS[@]}" --encoders "$ENC" --encoders-from $CK --prepare-only \
        --threads 1 --no-progress
    ;;
  shares)  # last session's mix counted on the frames in the loss: tasks 1-4 0.30, task-5 demonstrations 0.35 and
           # learner states 0.35, each split by frames; a masked root's share raised by its drawn / counted frames
    "$PY" - "$ENC" "${ROOTS[@]}" <<'PYEOF'
import sys, numpy as np
from vla.token_cache import cache_folder
enc, roots = sys.argv[1], sys.argv[2:]
groups = [[0], [1, 2, 3, 4], [5, 6]]
share = [0.30, 0.35, 0.35]
drawn, kept = [], []
for r in roots:
    pad = np.load(cache_folder(enc, r, 10) / "action_is_pad.npy", mmap_mode="r")
    drawn.append(len(pad)); kept.append(int((~np.asarray(pad).all(axis=1)).sum()))
w = [0.0] * len(roots)
for g, s in zip(groups, share):
    for i in g:
        w[i] = s * kept[i] / sum(kept[j] for j in g) * drawn[i] / kept[i]
total = sum(w)
print(",".join(f"{x / total:.4f}" for x in w))
print("drawn", drawn, "counted", kept, file=sys.stderr)
PYEOF
    ;;
  train)
    [ -n "$SHARES" ] || { echo "set SHARES, one weight per root (bash $0 shares)" >&2; exit 2; }
    resume=(); [ -d "$RUN/checkpoints" ] && resume=(--resume)
    cli train --config forceu-vla --data "${ROOTS[@]}" --encoders "$ENC" --init-from $CK --out "$RUN" \
        --steps "$STEPS" --batch-size 64 --warmup-steps 100 --ema-decay 0.99 --data-shares "$SHARES" \
        --save-every 200 --threads 1 --no-progress "${resume[@]}"
    ;;
  paired|paired200)  # task 5's 67 episodes of the stratified layout; paired200: then the other 133, in order
    REC=$MAIN/docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json
    idx=0-198:3; [ "$1" = paired200 ] && idx=0-198:3,0-199
    . "$HERE/avx2_kernels.sh"
    FORCEU_TICK=python "${T[@]}" nice -n 10 "$PY" "$HERE/survey_finetune_paired.py" \
        "vla:$RUN/checkpoints/$(printf %08d "$STEPS")" --record "$REC" --record-code 33c1bb0 --indices "$idx" \
        --out "$MAIN/out/s32h-ft/paired-avx2.jsonl"
    ;;
  *) echo "usage: $0 data|changed|cache|shares|train|paired|paired200" >&2; exit 2 ;;
esac
