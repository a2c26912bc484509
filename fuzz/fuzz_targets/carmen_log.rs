//! The CARMEN text reader on arbitrary bytes, strict and skipping malformed lines.
#![no_main]

use std::io::Cursor;
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use meshslam_sim::dataset::{ReadOptions, carmen};

fuzz_target!(|bytes: &[u8]| {
    for skip_malformed in [false, true] {
        let options = ReadOptions {
            skip_malformed,
            ..ReadOptions::default()
        };
        let _ = carmen::parse_carmen(Cursor::new(bytes), Path::new("fuzz.clf"), options);
    }
});
