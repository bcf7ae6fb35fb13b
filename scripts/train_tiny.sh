#!/usr/bin/env bash
# Trains the shipped tiny CCM checkpoint (src/mirascene/weights/tiny-ccm) with the project's own
# commands: data engine -> VAE -> pre-training (object views) -> fine-tuning (scene views).
# Usage: bash scripts/train_tiny.sh [WORK_DIR]   (default /tmp/mirascene-tiny; about 65 min on 2 cores)
# Every seed is fixed below; MODEL_CARD.md records the wall times and validation numbers.
set -euo pipefail
WORK=${1:-/tmp/mirascene-tiny}
HELD_OUT=(chair lamp mug vase duck)     # families the checkpoint never sees (the demo uses them)
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
mkdir -p "$WORK"
t0=$SECONDS
stamp() { echo "[$((SECONDS - t0)) s] $*"; }

stamp "data"
[ -f "$WORK/objects/index/00000-of-00001.jsonl" ] || mira-scene data objects --preset tiny --quiet --seed 1 \
    --count 6000 --exclude-families "${HELD_OUT[@]}" --out "$WORK/objects"
[ -f "$WORK/scenes/index/00000-of-00001.jsonl" ] || mira-scene data scenes --preset tiny --quiet --seed 2 \
    --count 600 --exclude-families "${HELD_OUT[@]}" --out "$WORK/scenes"
[ -f "$WORK/val-objects/index/00000-of-00001.jsonl" ] || mira-scene data objects --preset tiny --quiet \
    --seed 3 --count 64 --out "$WORK/val-objects"
[ -f "$WORK/val-scenes/index/00000-of-00001.jsonl" ] || mira-scene data scenes --preset tiny --quiet \
    --seed 4 --count 16 --out "$WORK/val-scenes"

stamp "vae"
[ -f "$WORK/vae/model.safetensors" ] || mira-scene train --preset tiny --stage vae \
    --data "$WORK/objects" --val-data "$WORK/val-objects" --out "$WORK/vae" \
    --steps "${VAE_STEPS:-600}" --batch-size 8 --lr 5e-4 --final-lr 1e-4 --val-samples 16 \
    --val-every 200 --checkpoint-every 200 --log-every 25

stamp "pretrain"
[ -f "$WORK/pretrain/model.safetensors" ] || mira-scene train --preset tiny --stage pretrain \
    --layout ccm --data "$WORK/objects" --val-data "$WORK/val-objects" --vae "$WORK/vae" \
    --out "$WORK/pretrain" --steps "${PRETRAIN_STEPS:-3000}" --batch-size 8 --lr 5e-4 \
    --final-lr 1e-4 --val-samples 16 --val-every 1000 --checkpoint-every 500 --log-every 25

stamp "finetune"
[ -f "$WORK/finetune/model.safetensors" ] || mira-scene train --preset tiny --stage finetune \
    --layout ccm --data "$WORK/scenes" --val-data "$WORK/val-scenes" --init "$WORK/pretrain" \
    --out "$WORK/finetune" --steps "${FINETUNE_STEPS:-500}" --batch-size 8 --lr 2e-4 \
    --final-lr 5e-5 --val-samples 16 --val-every 250 --checkpoint-every 250 --log-every 25

stamp "done"
