#!/usr/bin/env bash
# Scores a weights set on held-out synthetic BOP frames, with the segmentation and with the
# ground-truth visible boxes (bb8 eval --known-boxes), so that sets can be compared without
# looking at real images. The frames come from `bb8 synth` with a seed no training run uses.
#   bash scripts/synth_eval.sh [WEIGHTS] [OUT_DIR]     (BB8=path/to/bb8 skips the build)
# WEIGHTS defaults to the shipped assets/weights/bb8-lmo.safetensors, OUT_DIR to target/synth-eval.
# env: SYNTH_SEED (default 991), SYNTH_COUNT (default 30 images), SYNTH_PER_IMAGE (default 4 objects),
#      SYNTH_ARGS (more `bb8 synth` options for a new set, e.g. "--light-ambient 0.3,0.9"),
#      EVAL_ARGS (more `bb8 eval` options for both runs, e.g. "--box-depth off"; the output files
#      then carry a suffix made of them, e.g. NAME.box-depth-off.csv).
set -euo pipefail
cd "$(dirname "$0")/.."
weights=${1:-assets/weights/bb8-lmo.safetensors}
out=${2:-target/synth-eval}
seed=${SYNTH_SEED:-991}
count=${SYNTH_COUNT:-30}
per_image=${SYNTH_PER_IMAGE:-4}
[ -f "$weights" ] || { echo "error: $weights: no such weights file" >&2; exit 1; }
[ -n "${BB8:-}" ] || cargo build --release -p bb8-cli
bb8=${BB8:-target/release/bb8}
mkdir -p "$out"
ds="$out/lmo-synth-seed$seed"
if [ ! -d "$ds" ]; then
  tmp="$ds.partial"
  rm -rf "$tmp"
  "$bb8" synth --objects 1,5,6,8,9,10,11,12 --count "$count" --per-image "$per_image" --split test \
      --seed "$seed" ${SYNTH_ARGS:-} --out "$tmp"
  # The frames are rendered from the bundled models, so those are the evaluation models too.
  cp -r assets/lmo/models "$tmp/models_eval"
  mv "$tmp" "$ds"
fi
name=$(basename "$weights" .safetensors)
if [ -n "${EVAL_ARGS:-}" ]; then
  name="$name.$(echo "$EVAL_ARGS" | tr -s ' ' '-' | tr -cd 'A-Za-z0-9.,_-' | sed 's/^-*//')"
fi
"$bb8" eval --dataset "$ds" --weights "$weights" --out "$out/$name.csv" ${EVAL_ARGS:-} \
    | tee "$out/$name.txt"
"$bb8" eval --dataset "$ds" --weights "$weights" --out "$out/$name.known_boxes.csv" --known-boxes \
    ${EVAL_ARGS:-} | tee "$out/$name.known_boxes.txt"
