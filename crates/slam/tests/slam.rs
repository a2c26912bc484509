//! The crate's integration tests, one binary: each owner's tests are modules
//! (`local_*` local SLAM, `global_*` global SLAM, `landmark_*` landmark SLAM, `explore_*`
//! exploration, task split and relays).
//! Pure crate: no test here reads files (real-data tests live in meshslam-sim).

// A test binary: shared helpers (worlds, sensors) may unwrap like the tests do.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod explore_loop;
mod explore_relay;
mod explore_world;
mod global_loop;
mod landmark_synthetic;
mod local_cow;
mod local_filter;
mod local_matcher;
mod local_world;
mod merge_multi;
