#!/usr/bin/env bash
# docs/training-notes.md, experiments 7 and 8: 3,000 more pre-training steps of the shipped
# tiny-ccm (object views), then 500 fine-tuning steps (scene views), with train_tiny.sh's flags;
# then the checkpoint is shipped into WORK/ship (the shipped sampler and inlier tolerance) and
# measured by benchmarks/model_card.py. Experiments 7-11 continued the checkpoint of experiment 5
# (`git show 1168849:src/mirascene/weights/tiny-ccm/...`), shipped with guidance 5 and the
# paper's inlier tolerance; the script now continues the shipped one (experiment 13).
# Usage: [FAMILY_WEIGHTS="F=W ..."] [MODEL_FLAGS="..."] bash scripts/continue_tiny.sh [WORK]
#   (~26 min on 2 cores)
#   experiment 7: bash scripts/continue_tiny.sh /tmp/exp7
#   experiment 8: FAMILY_WEIGHTS="random_urdf=25" bash scripts/continue_tiny.sh /tmp/exp8
#   (the object views' family draw weights, mira-scene data --family-weights; default: equal)
#   experiment 10: MODEL_FLAGS="--logit-mean 1.0" bash scripts/continue_tiny.sh /tmp/exp10
#   (model switches of mira-scene train for both stages, e.g. the flow's time density)
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH=$PWD/.venv/bin:$PATH
W=${1:-/tmp/exp7}
HELD=(chair lamp mug vase duck)
t0=$SECONDS; stamp() { echo "[$((SECONDS - t0)) s] $*"; }
stamp data
[ -f $W/objects/index/00000-of-00001.jsonl ] || OMP_NUM_THREADS=1 mira-scene data objects --preset tiny --quiet --seed 1 --count 6000 --exclude-families "${HELD[@]}" ${FAMILY_WEIGHTS:+--family-weights $FAMILY_WEIGHTS} --out $W/objects & a=$!
[ -f $W/scenes/index/00000-of-00001.jsonl ] || OMP_NUM_THREADS=1 mira-scene data scenes --preset tiny --quiet --seed 2 --count 600 --exclude-families "${HELD[@]}" --out $W/scenes & b=$!
wait ${a:-} || { echo "object views failed" >&2; exit 1; }  # set -e does not see jobs
wait ${b:-} || { echo "scene views failed" >&2; exit 1; }
[ -f $W/val-objects/index/00000-of-00001.jsonl ] || mira-scene data objects --preset tiny --quiet --seed 3 --count 64 --out $W/val-objects
[ -f $W/val-scenes/index/00000-of-00001.jsonl ] || mira-scene data scenes --preset tiny --quiet --seed 4 --count 16 --out $W/val-scenes
export OMP_NUM_THREADS=2
stamp pretrain
resume=(); [ -f $W/pretrain/state.pt ] && resume=(--resume)
[ -f $W/pretrain/finished ] || { mira-scene train --quiet --out $W/pretrain --steps 3000 "${resume[@]}" \
    --preset tiny --stage pretrain --layout ccm --data $W/objects --val-data $W/val-objects \
    --vae src/mirascene/weights/tiny-ccm/vae --init src/mirascene/weights/tiny-ccm \
    --batch-size 16 --lr 6e-4 --final-lr 6e-4 --warmup-steps 200 --ema-decay 0.999 --ema-warmup --compile-blocks \
    --val-samples 16 --val-every 1000 --checkpoint-every 250 --log-every 25 ${MODEL_FLAGS:-} && touch $W/pretrain/finished; }
stamp finetune
resume=(); [ -f $W/finetune/state.pt ] && resume=(--resume)
[ -f $W/finetune/finished ] || { mira-scene train --quiet --out $W/finetune --steps 500 "${resume[@]}" \
    --preset tiny --stage finetune --layout ccm --data $W/scenes --val-data $W/val-scenes --init $W/pretrain \
    --vae src/mirascene/weights/tiny-ccm/vae \
    --batch-size 16 --lr 3e-4 --final-lr 3e-4 --warmup-steps 50 --ema-decay 0.99 --ema-warmup --compile-blocks \
    --val-samples 16 --val-every 250 --checkpoint-every 250 --log-every 25 ${MODEL_FLAGS:-} && touch $W/finetune/finished; }
stamp ship
mkdir -p $W/ship && cp src/mirascene/weights/tiny-ccm/training.json $W/ship/  # the VAE's record
python scripts/ship_checkpoint.py $W $W/ship --steps 25 --guidance-scale 3 --layout-temperature 0 --align-alpha 0.1
stamp model_card
python benchmarks/model_card.py --checkpoint $W/ship --threads 2 --work $W/card --out $W/model_card.json
stamp done
