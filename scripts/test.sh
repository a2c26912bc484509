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

# Kernel link-impairment tests (sim/tests/impair.rs) need ip, tc (iproute2) and nft
# (nftables); install them quietly when missing and we are root with apt-get. Without them
# those tests print SKIPPED with the reason.
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    missing=""
    command -v ip >/dev/null 2>&1 && command -v tc >/dev/null 2>&1 || missing="$missing iproute2"
    command -v nft >/dev/null 2>&1 || missing="$missing nftables"
    if [ -n "$missing" ]; then
        echo "installing$missing for the link-impairment tests"
        # shellcheck disable=SC2086
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing) >/dev/null \
            || echo "note: could not install$missing; kernel impairment tests will be skipped."
    fi
fi

cargo test --workspace --locked "$@"
