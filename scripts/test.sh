#!/usr/bin/env bash
# Runs every test of the workspace, doing its own set-up first. This is the README's test
# command; .ci/run calls it too.
#
#   bash scripts/test.sh            # everything
#   bash scripts/test.sh -- FILTER  # pass a filter through to the test binaries
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo not found. Install the Rust toolchain (https://rustup.rs), then rerun." >&2
    exit 1
fi

# Real datasets: the tests that use them read ../shared/datasets (or $MESHSLAM_DATASETS)
# and say clearly when they are skipped.
if [ -z "${MESHSLAM_DATASETS:-}" ] && [ ! -d ../shared/datasets ]; then
    echo "note: ../shared/datasets not found; real-data tests will be skipped (see docs/datasets.md)."
fi

# The end-to-end tests (tests/e2e) spawn the real agent and relay binaries, which they look
# for next to their own executable: build them first, in the same (dev) profile and target
# directory as `cargo test` (the test profile inherits dev, so nothing is built twice).
cargo build --locked -p meshslam-agent -p meshslam-relay

cargo test --workspace --locked "$@"
