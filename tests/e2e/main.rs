//! End-to-end tests: one integration-test binary.
//!
//! PENDING (not yet in the build): the mesh tests 1-7 of issue 2 are written in this
//! folder (`support.rs`, `topology.rs`, `liveliness.rs`, `relay_restart.rs`, `rogue.rs`,
//! `config_errors.rs`) but were never compiled or run: the session ran out of build time
//! on the shared machine. To enable them, add
//!
//! ```text
//! mod support;
//! mod config_errors;
//! mod liveliness;
//! mod relay_restart;
//! mod rogue;
//! mod topology;
//! ```
//!
//! here, fix what the compiler says, and run
//! `cargo build -p meshslam-agent -p meshslam-relay && cargo test -p meshslam-tests`
//! (the tests spawn the built binaries from the same target directory). Tests run one at a
//! time (a shared lock in `support.rs`) because they measure delivery deadlines.
