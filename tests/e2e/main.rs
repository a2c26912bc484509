//! End-to-end tests: one integration-test binary, real processes and real sockets.
//!
//! Issue 2's mesh tests 1-7, on 127.0.0.1 with ephemeral ports and multicast scouting off.
//! Some spawn the real `meshslam-agent` / `meshslam-relay` binaries, which must be built
//! first in the same profile and target directory (`bash scripts/test.sh` does this:
//! `cargo build --locked -p meshslam-agent -p meshslam-relay`, then `cargo test`). Tests
//! run one at a time (a shared lock in `support.rs`) because they measure delivery
//! deadlines on a small machine.
//!
//! `compose.rs`: issue 7's tests of the docker-compose mission in real containers (skipped
//! without Docker, failing instead when CI=true; they need root for the netns impairment).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod agent_kill;
mod compose;
mod config_errors;
mod global;
mod liveliness;
mod partition;
mod relay_restart;
mod rogue;
mod security;
mod store_repair;
mod support;
mod topology;
