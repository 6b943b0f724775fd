#!/usr/bin/env bash
# Cross-architecture check (README "Cross-compilation"): builds the demo for this x86-64 machine
# and for aarch64-unknown-linux-gnu, runs both on the bundled LM-O images (the aarch64 one under
# qemu-aarch64) and compares their poses: the same objects found, translations within 0.1 mm and
# rotations within 0.01 deg (scripts/compare_poses.py).
#
# usage: scripts/cross_check.sh [WEIGHTS]      (default: the shipped assets/weights/bb8-lmo.safetensors)
# needs: rustup target add aarch64-unknown-linux-gnu; apt-get install gcc-aarch64-linux-gnu qemu-user
#
# The aarch64 demo is built as the README shows (`--release`); the x86-64 one with cargo's `test`
# profile (opt-level 2, see Cargo.toml), so that in CI it reuses what scripts/test.sh compiled
# and only the aarch64 build starts cold. Optimisation does not change the poses (Rust does no
# fast-math), so the two profiles need not match. env: CROSS_CHECK_X86_PROFILE (default test),
# CROSS_CHECK_ARM_PROFILE (default release), CROSS_CHECK_OUT (default target/cross-check-out),
# CARGO_TARGET_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."

weights="${1:-assets/weights/bb8-lmo.safetensors}"
x86_profile="${CROSS_CHECK_X86_PROFILE:-test}"
arm_profile="${CROSS_CHECK_ARM_PROFILE:-release}"
target_dir="${CARGO_TARGET_DIR:-target}"
out="${CROSS_CHECK_OUT:-$target_dir/cross-check-out}"
arm=aarch64-unknown-linux-gnu
sysroot=/usr/aarch64-linux-gnu

if [ ! -f "$weights" ]; then
  echo "error: $weights: no such weights file (pass one as the first argument)" >&2
  exit 1
fi
for tool in aarch64-linux-gnu-gcc qemu-aarch64 python3; do
  command -v "$tool" >/dev/null || { echo "error: $tool not found (see the usage above)" >&2; exit 1; }
done

# The folder cargo writes a profile's binaries to.
profile_dir() { case "$1" in dev | test) echo debug ;; bench) echo release ;; *) echo "$1" ;; esac; }

# --workspace --examples: the features scripts/test.sh's build unified (every member, with its
# dev-dependencies), so after it only our own crates are built again (30 s in CI); with
# `-p bb8-examples` cargo unified other features and rebuilt candle, and a clean CI machine
# ran out of disk.
cargo build --profile "$x86_profile" --workspace --examples
cargo build --profile "$arm_profile" -p bb8-examples --example demo --target "$arm"
x86_demo="$target_dir/$(profile_dir "$x86_profile")/examples/demo"
arm_demo="$target_dir/$arm/$(profile_dir "$arm_profile")/examples/demo"

rm -rf "$out"
mkdir -p "$out/x86_64" "$out/aarch64"
echo "== x86_64"
"$x86_demo" --weights "$weights" --out-dir "$out/x86_64"
echo "== aarch64 (qemu-aarch64)"
qemu-aarch64 -L "$sysroot" "$arm_demo" --weights "$weights" --out-dir "$out/aarch64"
echo "== poses, x86_64 beside aarch64"
python3 scripts/compare_poses.py "$out/x86_64/poses.json" "$out/aarch64/poses.json" --labels=x86_64,aarch64
