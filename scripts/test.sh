#!/usr/bin/env bash
# The project's test command (README "Run the tests"). Runs every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --all-targets
cargo test --workspace --doc
