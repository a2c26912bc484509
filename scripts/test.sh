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

# System packages some tests need, installed quietly when missing and we are root with
# apt-get: ip, tc (iproute2) and nft (nftables) for the kernel link-impairment tests
# (sim/tests/impair.rs), chromium and chromedriver for the console's real-browser test
# (console/tests/browser.rs). Without them those tests print SKIPPED with the reason (the
# browser test fails instead when CI=true).
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    missing=""
    command -v ip >/dev/null 2>&1 && command -v tc >/dev/null 2>&1 || missing="$missing iproute2"
    command -v nft >/dev/null 2>&1 || missing="$missing nftables"
    command -v chromium >/dev/null 2>&1 || missing="$missing chromium"
    command -v chromedriver >/dev/null 2>&1 || missing="$missing chromium-driver"
    # docker-compose for the container tests (tests/e2e/compose.rs), when Docker is here.
    if command -v docker >/dev/null 2>&1 && ! command -v docker-compose >/dev/null 2>&1; then
        missing="$missing docker-compose"
    fi
    if [ -n "$missing" ]; then
        echo "installing$missing (system packages some tests need)"
        # shellcheck disable=SC2086
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing) >/dev/null \
            || echo "note: could not install$missing; the tests that need them will say so."
    fi
fi

# The console's MCAP test (console/tests/record.rs) reads its recording back with a standard
# reader, the Python `mcap` package; installed quietly when python3 has pip and lacks it
# (without it the test says SKIPPED for that check, and fails under CI=true).
if command -v python3 >/dev/null 2>&1 && ! python3 -c "import mcap" >/dev/null 2>&1; then
    python3 -m pip install --quiet mcap >/dev/null 2>&1 \
        || echo "note: could not pip install mcap; the console's MCAP test will say so."
fi

# The end-to-end tests (tests/e2e) spawn the real agent and relay binaries, which they look
# for next to their own executable. `cargo test --workspace` builds them in the same run
# (agent/ and relay/ each have an integration test, and Cargo builds a package's binaries
# for its integration tests), so they share one feature resolution with everything else;
# a separate `cargo build -p ...` would resolve features differently and compile zenoh twice.

# The container tests (tests/e2e/compose.rs) need the Docker daemon and docker-compose; they
# build their images themselves from this run's binaries (deploy/build-images.sh --bin-dir).
if ! docker info >/dev/null 2>&1; then
    echo "note: Docker is not usable here; the container tests will be skipped (they fail when CI=true)."
fi

cargo test --workspace --locked "$@"
