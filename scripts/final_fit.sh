#!/usr/bin/env bash
# Issue 32 item 2: the final fit from scratch on the final aggregate (docs/vla.md "The final fit from scratch",
# docs/results/final-fit/). Two fits of forceu-vla on runs/vid-ft's nine roots and data shares, the same steps,
# schedule and seed, EMA on: plain (forceu train) and with the view input (scripts/view_input_train.py --config).
#
#   bash scripts/final_fit.sh plain|view          (from a clean worktree of the commit; MAIN=/work/main; resumable:
#                                                  the same command continues a run that has checkpoints)
#   bash scripts/final_fit.sh view0                   (the view fit with its view projection's weights zeroed)
#   bash scripts/final_fit.sh check|paired RUN SEED   (from a worktree of 33c1bb0 with the vla/ patch of 384dbbc,
#       as scripts/view_input_dagger.sh check|paired: the shipped model's selection record's tree and kernels)
#   bash scripts/final_fit.sh check14|paired14 RUN SEED   (the same tree: the layout's 133 tasks 1-4 episodes)
#   bash scripts/final_fit.sh data14    (from a clean worktree: the Markov labeller's tasks 1-4 demonstrations on the
#       120 training subjects data/s32-markov-t14 lacks, data/ff-markov-t14; resumable; then forceu dataset check)
#   bash scripts/final_fit.sh plain10|view10   (the same two fits on the ten roots: the nine and data/ff-markov-t14,
#       the Markov tasks 1-4 share 0.2186 split between its two roots by frames, 4,924 : 29,452, every other share
#       as before: runs/ff-10-plain, runs/ff-10-view; then `paired|paired14 10-plain|10-view SEED`)
set -euo pipefail
MAIN=${MAIN:-/work/main}
PY=${PY:-$MAIN/.venv/bin/python}
HERE=$(cd "$(dirname "$0")" && pwd)
CK=checkpoints/forceu-vla+pool-dagger
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
T=(/usr/bin/time -f "%e s wall, %U user %S sys, %M kB peak")
D=$MAIN/data
ROOTS=("$D/s32-markov-t14" "$D/s32h-mask-survey-train" "$D/s32h-mask-s32-survey-t5" "$D/s32h-mask-s32-survey-t5b"
       "$D/s32h-survey-changed" "$D/s32h-lf-survey-train" "$D/s32h-lf-survey-t5" "$D/vid-lf-t5" "$D/vid-lf-t5b")
SHARES=0.2186,0.1271,0.0517,0.0866,0.0110,0.0748,0.1803,0.1668,0.0832   # runs/vid-ft/run.json's
ENC=$MAIN/runs/s32-enc
VIEWS=$MAIN/runs/vid-views
STEPS=${STEPS:-6000}
# the recipe's final fit (scenarios/commands/dagger.py _train_argv from scratch): warmup 200; EMA 0.999 (its command)
COMMON=(--steps "$STEPS" --batch-size 64 --lr 3e-4 --warmup-steps 200 --ema-decay 0.999 --seed 0
        --save-every 250 --threads 1)
AGG=""
case "${1:-}" in
  plain10|view10)  # the tasks 1-4 rule's larger aggregate (docs/results/final-fit/, "Tasks 1-4")
    ROOTS+=("$D/ff-markov-t14")
    SHARES=0.0313,0.1271,0.0517,0.0866,0.0110,0.0748,0.1803,0.1668,0.0832,0.1873
    AGG=10-; set -- "${1%10}" "${@:2}" ;;
esac
case "${1:-}" in
  plain)
    RUN=$MAIN/runs/ff-${AGG}plain
    if [ -d "$RUN/checkpoints" ]; then args=(--resume); else args=(--config forceu-vla --data-shares "$SHARES"); fi
    "${T[@]}" nice -n 10 "$PY" -m scenarios.cli train --data "${ROOTS[@]}" --encoders "$ENC" --encoders-from $CK \
        --out "$RUN" "${COMMON[@]}" --no-progress --json "${args[@]}"
    ;;
  view)
    RUN=$MAIN/runs/ff-${AGG}view
    if [ -d "$RUN/checkpoints" ]; then args=(--resume); else args=(); fi
    "${T[@]}" nice -n 10 "$PY" "$HERE/view_input_train.py" --config forceu-vla --data "${ROOTS[@]}" \
        --encoders "$ENC" --views "$VIEWS" --out "$RUN" "${COMMON[@]}" --data-shares "$SHARES" "${args[@]}"
    ;;
  check|paired|check14|paired14)  # check: the shipped model's 48 and 54 on the patched tree; paired: RUN's last
    # checkpoint on the 67 task-5 episodes of the stratified layout with noise seed SEED (0: the name itself);
    # check14 / paired14: the same on tasks 1-4 (the shipped model's 1 and 2; the 133 indices 0-199 not 0-198:3)
    REC=$MAIN/docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json
    OUT=$MAIN/out/final-fit
    mkdir -p "$OUT"
    . "$HERE/avx2_kernels.sh"
    pair() { FORCEU_TICK=python "${T[@]}" nice -n 10 "$PY" "$HERE/survey_finetune_paired.py" "$1" --record "$REC" \
        --record-code 33c1bb0 --indices "$2" --allow-dirty --out "$3"; }
    case "$1" in
      check) pair "vla:$CK" 48,54 "$OUT/shipped-check-avx2.jsonl"; exit 0 ;;
      check14) pair "vla:$CK" 1,2 "$OUT/shipped-check14-avx2.jsonl"; exit 0 ;;
    esac
    name=${2:?RUN: plain or view}; seed=${3:?SEED}
    ck=$MAIN/runs/ff-$name/checkpoints/$(printf %08d "$STEPS")
    policy="vla:$ck"; [ "$seed" = 0 ] || policy="vla:$ck?seed=$seed"
    if [ "$1" = paired ]; then
      pair "$policy" 0-198:3 "$OUT/$name-seed$seed-avx2.jsonl"
    else
      pair "$policy" "$(seq 0 199 | awk '$1 % 3' | paste -sd,)" "$OUT/$name-t14-seed$seed-avx2.jsonl"
    fi
    ;;
  view0)  # the view-input fit with its view projection's weights zeroed (bias kept): runs/ff-view0, then
    # `paired view0 0` asks whether the policy uses the view numbers (docs/results/final-fit/, "The view input's use")
    src=$MAIN/runs/ff-view/checkpoints/$(printf %08d "$STEPS"); dst=$MAIN/runs/ff-view0/checkpoints/$(printf %08d "$STEPS")
    mkdir -p "$dst" && cp "$src"/{config.json,stats.json,train_state.json} "$dst"/
    "$PY" -c "import sys; from safetensors.torch import load_file, save_file; d = load_file(sys.argv[1]); \
d['view_proj.weight'] = d['view_proj.weight'] * 0; save_file(d, sys.argv[2])" "$src/model.safetensors" "$dst/model.safetensors"
    ;;
  data14)  # the tasks 1-4 data a larger aggregate would add (docs/results/final-fit/, "Tasks 1-4"): every training
    # subject (scenarios.protocol.model.TRAINING_SUBJECTS) but data/s32-markov-t14's 20, as scripts/survey_finetune.sh
    # collected those (Markov labeller, one repetition, two attempts)
    S14=1-3,5-7,9,20,22-27,29-34,36-40,42-48,50-52,54-57,59-62,64-67,69-72,74-77,79-82,84-87,89-92,94-97,99,104-105
    S14=$S14,107-115,117-153
    "${T[@]}" nice -n 10 "$PY" -m scenarios.cli collect --out "$D/ff-markov-t14" --subjects "$S14" --tasks 1-4 \
        --repetitions 1 --workers 1 --max-attempts 2 --no-progress
    "$PY" -m scenarios.cli dataset check "$D/ff-markov-t14"
    ;;
  *) echo "usage: $0 plain|view|plain10|view10|view0|check|check14|paired|paired14 RUN SEED|data14" >&2; exit 2 ;;
esac
