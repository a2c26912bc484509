//! The `meshslam-agent` binary as a user runs it. Besides checking the binary itself, this
//! integration test makes `cargo test --workspace` build the binary (Cargo builds a
//! package's binaries for its integration tests) with the same feature resolution as every
//! other test, which the end-to-end suite (tests/e2e) relies on to find it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::Command;

#[test]
fn print_config_shows_flags_over_defaults_and_exits_0() {
    let out = Command::new(env!("CARGO_BIN_EXE_meshslam-agent"))
        .args(["--robot-id", "7", "--no-connect", "--print-config"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("robot_id = 7"), "{text}");
    assert!(text.contains("connect = []"), "{text}");
}
