//! End-to-end tests: one integration-test binary, real processes and real sockets.
//!
//! Issue 2's mesh tests 1-7, on 127.0.0.1 with ephemeral ports and multicast scouting off.
//! Some spawn the real `meshslam-agent` / `meshslam-relay` binaries, which they find next
//! to their own executable (`cargo test --workspace` builds them in the same run, because
//! the agent and relay packages have integration tests of their own). The
//! process tests run one at a time (`support::SERIAL`) because they measure delivery
//! deadlines on a small machine.
//!
//! `compose.rs`: issue 7's tests of the docker-compose mission in real containers (skipped
//! without Docker, failing instead when CI=true; they need root for the netns impairment).
//! They are the scenarios of one test (`compose::compose_scenarios`), so they occupy one
//! of libtest's two threads while the process tests run one by one on the other: both
//! kinds mostly wait on timed schedules (a 60 s cut, 2 minutes of loss), together using
//! about one of CI's two cores, and their own networks and ports keep them apart.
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
mod seen;
mod store_repair;
mod support;
mod topology;
