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
    --overlays 3,102,438,770 --overlay-dir docs/eval/overlays --overlay-format jpg | tee docs/eval/eval.txt
"$bb8" predict --weights "$weights" --images assets/lmo-dev/rgb --camera "$camera" \
    --out-dir docs/predict --overlay-format jpg --json docs/predict/poses.json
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
# Which way the real whites are off (session 22): the coarse net's maps on the frames as they are
# and with one colour channel scaled, then the whole pipeline on the frames with green x 0.92, and with
# known boxes on three of the copies.
wb=$(mktemp -d)
{
  echo "## python3 scripts/seg_maps.py $weights $lmo OUT"
  python3 scripts/seg_maps.py "$weights" "$lmo" "$wb/maps-as-is" | grep -v "sheets in"
  for change in "green 0.92" "green 1.08" "red 0.92" "red 1.08" "blue 0.92" "blue 1.08"; do
    set -- $change
    echo
    echo "## $1 x $2: python3 scripts/recolour_diag.py $lmo COPY $1 $2; python3 scripts/seg_maps.py $weights COPY OUT"
    python3 scripts/recolour_diag.py "$lmo" "$wb/$1-$2" "$1" "$2"
    python3 scripts/seg_maps.py "$weights" "$wb/$1-$2" "$wb/maps-$1-$2" | grep -v "sheets in"
  done
  echo
  echo "## green x 0.92: bb8 eval --dataset COPY --weights $weights"
  "$bb8" eval --dataset "$wb/green-0.92" --weights "$weights" --out "$wb/green.csv" \
      | sed -n '/^object  *targets/,/^mean over objects/p'
  # Session 33: the corner net's side of it, with the true boxes.
  for change in "green 0.92" "green 1.08" "red 1.08"; do
    set -- $change
    echo
    echo "## $1 x $2: bb8 eval --dataset COPY --weights $weights --known-boxes"
    "$bb8" eval --dataset "$wb/$1-$2" --weights "$weights" --out "$wb/kb.csv" --known-boxes \
        | sed -n '/^object  *targets/,/^mean over objects/p'
  done
} > docs/eval/white_balance.txt
rm -rf "$wb"
