//! The ROS bag reader on an arbitrary file (the reader takes a path, so each input is
//! written to a temp file first: slow, seed it with small bags).
#![no_main]

use libfuzzer_sys::fuzz_target;
use meshslam_sim::dataset::{ReadOptions, rosbag};

fuzz_target!(|bytes: &[u8]| {
    let Ok(dir) = tempfile::tempdir() else { return };
    let path = dir.path().join("fuzz.bag");
    if std::fs::write(&path, bytes).is_err() {
        return;
    }
    for skip_malformed in [false, true] {
        let options = ReadOptions {
            skip_malformed,
            ..ReadOptions::default()
        };
        let _ = rosbag::read_bag(&path, options);
    }
});
