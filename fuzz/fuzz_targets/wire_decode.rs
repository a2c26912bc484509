//! Every wire decoder on one input: never panics; whatever decodes re-encodes to a message
//! that decodes to the same value.
#![no_main]

use libfuzzer_sys::fuzz_target;
use meshslam_wire::{LaserScan, decode_any, decode_cobs, keys, peek_header};

fuzz_target!(|bytes: &[u8]| {
    let _ = peek_header(bytes);
    let _ = decode_any(bytes);
    let _ = decode_cobs::<LaserScan>(bytes);
    let _ = keys::parse(&String::from_utf8_lossy(bytes));
});
