#!/usr/bin/env bash
# The synthetic sets bb8's defaults and shipped weights are chosen on, rendered once and scored:
#   bash scripts/heldout.sh held DIR [bb8 eval options...]   the twelve held-out columns (seeds 993-1003,
#                                                            segmentation and known boxes) and the
#                                                            green-tinted set 1007 for information
#   bash scripts/heldout.sh tune DIR [bb8 eval options...]   the four tuning sets (1011-1017, segmentation)
#   bash scripts/heldout.sh balanced DIR [bb8 eval options...]  twelve more held-out columns (seeds
#                                                            2993-3003): the same six settings under
#                                                            a white-balancing camera (session 33)
# (BB8=path/to/bb8 skips the build; WEIGHTS=... scores another set, default the shipped one). Each set
# is `bb8 synth --objects 1,5,6,8,9,10,11,12 --count 60 --per-image 8 --split test --seed S` plus the
# options below (docs/training-log.md says which session added which), with the bundled models as
# models_eval/ (MODELS_EVAL=... another folder: the README's tuning-set tables used
# ../shared/data/lmo/models_eval, which moves their scores in the fourth decimal). Prints one markdown
# table row of pooled AR_MSSD / AR_MSPD cells and the mean AR_MSPD of the columns the rule counts
# (1007 is not counted). Every set is rendered into DIR/sS once and reused; the evaluations' outputs
# go to DIR/NAME.S[.kb].{csv,txt}, NAME from the options.
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-}
dir=${2:-}
case "$mode" in
  held | tune | balanced) ;;
  *) echo "usage: bash scripts/heldout.sh held|tune|balanced DIR [bb8 eval options...]" >&2; exit 2 ;;
esac
[ -n "$dir" ] || { echo "error: no output folder given" >&2; exit 2; }
shift 2
weights=${WEIGHTS:-assets/weights/bb8-lmo.safetensors}
models_eval=${MODELS_EVAL:-assets/lmo/models}
[ -f "$weights" ] || { echo "error: $weights: no such weights file" >&2; exit 1; }
[ -f "$models_eval/models_info.json" ] || { echo "error: $models_eval: no models_info.json" >&2; exit 1; }
[ -n "${BB8:-}" ] || cargo build --release -p bb8-cli
bb8=${BB8:-target/release/bb8}

occ="--max-occlusion 0.85 --max-occluders 3 --occluder-prob 0.75 --cluster-prob 0.5"
wide="--light-ambient 0.3,0.9 --light-diffuse 0.2,1.0"
wb="--white-balance 0.2 --light-green-tint 0.05"
declare -A opts=(
  [993]="" [995]="$wide" [997]="$occ" [999]="$occ --light-specular 0,0.6"
  [1001]="--max-distractors 16" [1003]="--object-tint 0.15" [1007]="--light-green-tint 0.1"
  [1011]="" [1013]="$occ $wide" [1015]="--light-green-tint 0.1" [1017]="--object-tint 0.15"
)
# The balanced columns: each held-out setting (seed S) under a white-balancing camera (seed S + 2000).
for seed in 993 995 997 999 1001 1003; do
  opts[$((seed + 2000))]="${opts[$seed]} $wb"
done
if [ "$mode" = held ]; then
  cells="993 993kb 995 995kb 997 997kb 999 999kb 1001 1001kb 1003 1003kb 1007 1007kb"
elif [ "$mode" = balanced ]; then
  cells="2993 2993kb 2995 2995kb 2997 2997kb 2999 2999kb 3001 3001kb 3003 3003kb"
else
  cells="1015 1017 1011 1013"
fi
name=$(echo "default $*" | tr -s ' ' '_' | tr -cd 'A-Za-z0-9.,_-' | sed 's/_$//')
mkdir -p "$dir"
for cell in $cells; do
  seed=${cell%kb}
  ds="$dir/s$seed"
  if [ ! -d "$ds" ]; then
    tmp="$ds.partial"
    rm -rf "$tmp"
    # shellcheck disable=SC2086
    "$bb8" synth --objects 1,5,6,8,9,10,11,12 --count 60 --per-image 8 --split test --seed "$seed" \
        ${opts[$seed]} --out "$tmp" > /dev/null
    cp -r "$models_eval" "$tmp/models_eval"
    mv "$tmp" "$ds"
  fi
  kb=()
  out="$dir/$name.$seed"
  if [ "$cell" != "$seed" ]; then
    kb=(--known-boxes)
    out="$out.kb"
  fi
  "$bb8" eval --dataset "$ds" --weights "$weights" --out "$out.csv" "${kb[@]}" "$@" > "$out.txt"
done
python3 - "$dir" "$name" $cells <<'PY'
import re, sys
d, name, cells = sys.argv[1], sys.argv[2], sys.argv[3:]
row, info, counted = [], [], []
for c in cells:
    seed, kb = (c[:-2], '.kb') if c.endswith('kb') else (c, '')
    txt = open(f'{d}/{name}.{seed}{kb}.txt').read()
    m = re.search(r'^pooled\s+\d+\s+\d+\s+([0-9.]+)\s+([0-9.]+)', txt, re.M)
    cell = f'{m.group(1)} / {m.group(2)}'
    if seed == '1007':
        info.append(cell)
    else:
        row.append(cell)
        counted.append(float(m.group(2)))
mean = f'{sum(counted) / len(counted):.4f}'
print('| ' + ' | '.join([name] + row + [mean] + info) + ' |')
PY
