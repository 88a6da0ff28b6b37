#!/usr/bin/env bash
# The recipe of the shipped models: generate the synthetic data in the simulated cell, train the three grasp
# networks on the same data and budget, train the YOLOv8n hole detector, evaluate each on held-out sets generated
# with other seeds, and write models/<name>/ with card.json. Every step is skipped when its output exists, and the
# training steps resume from their last checkpoint, so an interrupted recipe continues where it stopped.
#
#   bash scripts/train_models.sh            # all of it (hours on 2 CPU cores: see docs/results.md)
#   STEPS="data holes" bash scripts/train_models.sh
#   STEPS="holes-compare" bash scripts/train_models.sh   # yolov8s and yolo11n for the Table 3 comparison
#   STEPS="holes-lab" bash scripts/train_models.sh       # the lab bench's detector, fine-tuned from holes-yolov8n
#   STEPS="data ablation" bash scripts/train_models.sh   # Table 6 with 3 seeds each, scale-aware input (hours)
#   STEPS="data ablation-wide" bash scripts/train_models.sh   # the same at the paper's width (32 channels, 224 px)
set -euo pipefail
cd "$(dirname "$0")/.."
G=.venv/bin/graspfill
DATA=${DATA:-data}
RUNS=${RUNS:-runs}
STEPS=${STEPS:-"data grasp holes ship"}
# Hole-detector families compared with yolov8n on the same data and budget (the paper's Table 3): step holes-compare.
HOLE_MODELS=${HOLE_MODELS:-"yolov8s yolo11n"}
ARCHS=${ARCHS:-"simam-grcnn grcnn cbam-grcnn"}
LOG="$RUNS/recipe-commands.txt"
mkdir -p "$DATA" "$RUNS"

step() { printf '%s\n' "$*" >> "$LOG"; echo "+ $*" >&2; "$@"; }
has() { [[ " $STEPS " == *" $1 "* ]]; }

# Grasp training budget, identical for the three architectures.
GRASP_BUDGET=(--format jacquard --depth stereo --epochs 12 --batches-per-epoch 150 --batch-size 8 --optimizer adam
              --lr 1e-3)
GRASP_TRAIN=("${GRASP_BUDGET[@]}" --channels 16 --input-size 160 --seed 123)
# The ablation: every architecture on the same data and budget per seed, with the scale-aware input
# (px_per_diameter: the thinnest cartridge kind of a cell spans this many input pixels; docs/grasp.md).
ABLATION_SEEDS=${ABLATION_SEEDS:-"1 2 3"}
PX=${PX_PER_DIAMETER:-8}
# Its budget: the shipped models' by default; ABLATION_EPOCHS and ABLATION_BATCHES make a shorter one. Each epoch
# validates on 100 held-out images (the tiles of a scale-aware lab image make the whole split slow).
ABLATION_BUDGET=(--format jacquard --depth stereo --epochs "${ABLATION_EPOCHS:-12}"
                 --batches-per-epoch "${ABLATION_BATCHES:-150}" --batch-size 8 --optimizer adam --lr 1e-3
                 --val-images 100)

if has data; then
  [ -d "$DATA/grasp_train/field" ] || step $G data grasp --scenario scenarios/field.yaml --count 1200 --seed 100 --out "$DATA/grasp_train/field" --json
  [ -d "$DATA/grasp_train/lab" ]   || step $G data grasp --scenario scenarios/lab.yaml --count 800 --seed 200 --out "$DATA/grasp_train/lab" --json
  [ -d "$DATA/grasp_test/field" ]  || step $G data grasp --scenario scenarios/field.yaml --count 200 --seed 9100 --out "$DATA/grasp_test/field" --json
  [ -d "$DATA/grasp_test/lab" ]    || step $G data grasp --scenario scenarios/lab.yaml --count 100 --seed 9200 --out "$DATA/grasp_test/lab" --json
  [ -d "$DATA/holes_field" ]       || step $G data holes --scenario scenarios/field.yaml --count 500 --seed 300 --out "$DATA/holes_field" --json
  [ -d "$DATA/holes_test_field" ]  || step $G data holes --scenario scenarios/field.yaml --count 200 --seed 9300 --out "$DATA/holes_test_field" --json
fi

if has grasp; then
  for arch in $ARCHS; do
    out="$RUNS/explosive-$arch"
    if [ -f "$out/last.pt" ]; then resume=(--resume); else resume=(); fi
    step $G grasp train --data "$DATA/grasp_train" --arch "$arch" "${GRASP_TRAIN[@]}" --out "$out" "${resume[@]}" --json
  done
fi

ablation() {  # $1: channels, $2: input size; runs seed by seed, so every finished seed is a paired comparison
  local tag="c$1-$2-p$PX-e${ABLATION_EPOCHS:-12}x${ABLATION_BATCHES:-150}"
  for seed in $ABLATION_SEEDS; do
    for arch in $ARCHS; do
      out="$RUNS/ablation/$arch-$tag-s$seed"
      [ -f "$out/done" ] && continue
      if [ -f "$out/last.pt" ]; then resume=(--resume); else resume=(); fi
      step $G grasp train --data "$DATA/grasp_train" --arch "$arch" "${ABLATION_BUDGET[@]}" --channels "$1" \
        --input-size "$2" --px-per-diameter "$PX" --seed "$seed" --out "$out" "${resume[@]}" --json
      touch "$out/done"
    done
  done
  step .venv/bin/python benchmarks/grasp_ablation.py --runs "$RUNS/ablation" --test "$DATA/grasp_test" \
    --out "$RUNS/ablation.json"
}

if has ablation; then ablation 16 160; fi
if has ablation-wide; then ablation 32 224; fi

if has holes; then
  out="$RUNS/holes-yolov8n"
  if [ -f "$out/ultralytics/weights/last.pt" ]; then resume=(--resume); else resume=(); fi
  step $G holes train --data "$DATA/holes_field" --model yolov8n.yaml --epochs 12 --imgsz 320 --batch 16 --seed 0 --workers 1 --out "$out" "${resume[@]}" --json
fi

if has holes-compare; then
  for model in $HOLE_MODELS; do
    out="$RUNS/holes-$model"
    if [ -f "$out/ultralytics/weights/last.pt" ]; then resume=(--resume); else resume=(); fi
    [ -f "$out/model/weights.safetensors" ] || step $G holes train --data "$DATA/holes_field" --model "$model.yaml" --epochs 12 --imgsz 320 --batch 16 --seed 0 --workers 1 --out "$out" "${resume[@]}" --json
  done
fi

if has holes-lab; then
  [ -d "$DATA/holes_lab" ]      || step $G data holes --scenario scenarios/lab.yaml --count 400 --seed 400 --out "$DATA/holes_lab" --json
  [ -d "$DATA/holes_test_lab" ] || step $G data holes --scenario scenarios/lab.yaml --count 100 --seed 9400 --out "$DATA/holes_test_lab" --json
  out="$RUNS/holes-yolov8n-lab"
  if [ -f "$out/ultralytics/weights/last.pt" ]; then resume=(--resume); else resume=(); fi
  [ -f "$out/model/weights.safetensors" ] || step $G holes train --data "$DATA/holes_lab" --init models/holes-yolov8n --epochs 5 --imgsz 480 --batch 16 --seed 0 --workers 1 --out "$out" "${resume[@]}" --json
  step .venv/bin/python scripts/ship_models.py --data "$DATA" --runs "$RUNS" --archs --holes holes-yolov8n-lab
fi

if has ship; then
  step .venv/bin/python scripts/ship_models.py --data "$DATA" --runs "$RUNS" --archs $ARCHS
fi
