#!/usr/bin/env bash
# Regenerates the LM-O figures and numbers under docs/ for a weights set:
#   bash scripts/lmo_docs.sh [WEIGHTS] [LMO_DIR]     (BB8=path/to/bb8 skips the build)
# WEIGHTS defaults to the shipped assets/weights/bb8-lmo.safetensors; LMO_DIR to ../shared/data/lmo
# (the 20 real LM-O development images, BOP layout: validation only, never used for training).
set -euo pipefail
cd "$(dirname "$0")/.."
weights=${1:-assets/weights/bb8-lmo.safetensors}
lmo=${2:-../shared/data/lmo}
camera=572.4114,573.57043,325.2611,242.04899
[ -d "$lmo/test" ] || { echo "error: $lmo is not a BOP LM-O folder (no test/)" >&2; exit 1; }
[ -n "${BB8:-}" ] || cargo build --release -p bb8-cli
bb8=${BB8:-target/release/bb8}
mkdir -p docs/eval docs/predict
"$bb8" eval --dataset "$lmo" --weights "$weights" --out docs/eval/results_lmo-dev.csv \
    --report docs/eval/report.json --plot docs/eval/fig6.png \
    --overlays 3,102,438,770 --overlay-dir docs/eval/overlays | tee docs/eval/eval.txt
"$bb8" predict --weights "$weights" --images assets/lmo-dev/rgb --camera "$camera" \
    --out-dir docs/predict --json docs/predict/poses.json
# Diagnostics: the pose nets alone on the ground-truth visible boxes, and where the estimates of
# both runs go wrong (window off the object, or depth too large: shrunk corner predictions).
mkdir -p docs/eval/known_boxes
"$bb8" eval --dataset "$lmo" --weights "$weights" --out docs/eval/known_boxes/results_lmo-dev.csv \
    --known-boxes > docs/eval/known_boxes/eval.txt
{
  echo "## bb8 eval (segmentation): python3 scripts/localisation_errors.py docs/eval/results_lmo-dev.csv $lmo"
  python3 scripts/localisation_errors.py docs/eval/results_lmo-dev.csv "$lmo"
  echo
  echo "## bb8 eval --known-boxes: python3 scripts/localisation_errors.py docs/eval/known_boxes/results_lmo-dev.csv $lmo"
  python3 scripts/localisation_errors.py docs/eval/known_boxes/results_lmo-dev.csv "$lmo"
} > docs/eval/localisation.txt
