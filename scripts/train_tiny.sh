#!/usr/bin/env bash
# Trains the shipped tiny CCM checkpoint (src/mirascene/weights/tiny-ccm) with the project's own
# commands: data engine -> VAE -> pre-training (object views) -> fine-tuning (scene views).
# Usage: bash scripts/train_tiny.sh [WORK_DIR]   (default /tmp/mirascene-tiny)
# Every seed is fixed below; MODEL_CARD.md records the wall times and validation numbers and
# docs/training-notes.md why the recipe is what it is. Each stage skips itself when its
# weights exist, and a stage interrupted mid-run continues with --resume.
#
# Recipe (docs/training-notes.md, experiments 3, 5 and 13): the co-generation stages run as one
# process of two threads and batch 16 (faster than two DDP processes on two cores) with compiled
# transformer blocks, over the data preloaded into memory (latents encoded once), with a constant
# learning rate after a short warm-up and a warmed-up EMA of the weights (decay 0.999 for
# pre-training, 0.99 for the short fine-tuning): the EMA weights are validated and shipped, and a
# run of N steps is the same run stopped at N. 12,000 object views and 1,200 scenes; the flow's
# times drawn as t = sigmoid(1 + n) (--logit-mean 1.0, more training at high noise: experiments
# 10 and 13); 12,000 pre-training steps (the loop ran 62 samples/s on the quiet machine).
# The shipped checkpoint reused the previous VAE (copy src/mirascene/weights/tiny-ccm/vae/ into
# WORK/vae to do the same; the VAE stage then skips itself).
set -euo pipefail
WORK=${1:-/tmp/mirascene-tiny}
HELD_OUT=(chair lamp mug vase duck)     # families the checkpoint never sees (the demo uses them)
PROCS=${PROCS:-1}                       # training processes (torchrun when > 1)
LOGIT_MEAN=${LOGIT_MEAN:-1.0}           # flow time density t = sigmoid(m + n) (training notes 10, 13)
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-$((PROCS > 1 ? 1 : 2))}  # threads per process
mkdir -p "$WORK"
t0=$SECONDS
stamp() { echo "[$((SECONDS - t0)) s] $*"; }
index() { [ -f "$WORK/$1/index/00000-of-00001.jsonl" ]; }
# one stage: `stage RUN STEPS ARGS...` runs `mira-scene train --out RUN --steps STEPS ARGS...`
# (torchrun with PROCS > 1), with --resume when RUN holds a started run; RUN/finished-steps
# records a finished stage, which a rerun with the same STEPS skips
stage() {
  local out=$1 steps=$2; shift 2
  if [ "$(cat "$out/finished-steps" 2>/dev/null)" = "$steps" ]; then return 0; fi
  local resume=()
  [ -f "$out/state.pt" ] && resume=(--resume)
  if [ "$PROCS" -gt 1 ]; then
    torchrun --standalone --nproc_per_node "$PROCS" -m mirascene.cli train --out "$out" \
      --steps "$steps" "${resume[@]}" "$@"
  else
    mira-scene train --out "$out" --steps "$steps" "${resume[@]}" "$@"
  fi
  echo "$steps" > "$out/finished-steps"
}

stamp "data (objects and scenes side by side, one core each)"
index objects || mira-scene data objects --preset tiny --quiet --seed 1 \
    --count "${OBJECTS:-12000}" --exclude-families "${HELD_OUT[@]}" --out "$WORK/objects" &
index scenes || mira-scene data scenes --preset tiny --quiet --seed 2 \
    --count "${SCENES:-1200}" --exclude-families "${HELD_OUT[@]}" --out "$WORK/scenes" &
wait
index val-objects || mira-scene data objects --preset tiny --quiet \
    --seed 3 --count 64 --out "$WORK/val-objects"
index val-scenes || mira-scene data scenes --preset tiny --quiet \
    --seed 4 --count 16 --out "$WORK/val-scenes"

stamp "vae"
[ -f "$WORK/vae/model.safetensors" ] || PROCS=1 stage "$WORK/vae" "${VAE_STEPS:-600}" \
    --preset tiny --stage vae --data "$WORK/objects" --val-data "$WORK/val-objects" \
    --batch-size 8 --lr 5e-4 --final-lr 1e-4 \
    --val-samples 16 --val-every 200 --checkpoint-every 200 --log-every 25

stamp "pretrain"
stage "$WORK/pretrain" "${PRETRAIN_STEPS:-12000}" \
    --preset tiny --stage pretrain --layout ccm --data "$WORK/objects" \
    --val-data "$WORK/val-objects" --vae "$WORK/vae" \
    --batch-size 16 --lr 6e-4 --final-lr 6e-4 --warmup-steps 200 --ema-decay 0.999 --ema-warmup --compile-blocks \
    --val-samples 16 --val-every 1000 --checkpoint-every 250 --log-every 25 \
    --logit-mean "$LOGIT_MEAN"

stamp "finetune"
stage "$WORK/finetune" "${FINETUNE_STEPS:-500}" \
    --preset tiny --stage finetune --layout ccm --data "$WORK/scenes" \
    --val-data "$WORK/val-scenes" --init "$WORK/pretrain" \
    --batch-size 16 --lr 3e-4 --final-lr 3e-4 --warmup-steps 50 --ema-decay 0.99 --ema-warmup --compile-blocks \
    --val-samples 16 --val-every 250 --checkpoint-every 250 --log-every 25 \
    --logit-mean "$LOGIT_MEAN"

stamp "done"
