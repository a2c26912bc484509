//! The agent store's entry format: anything accepted holds exactly the payload it names.
#![no_main]

use libfuzzer_sys::fuzz_target;
use meshslam_agent::store::format;

fuzz_target!(|bytes: &[u8]| {
    let _ = format::peek_key(bytes);
    if bytes.len() > format::HEADER_LEN + format::DIGEST_LEN {
        let payload = &bytes[format::HEADER_LEN..bytes.len() - format::DIGEST_LEN];
        let named = format::content_hash(payload);
        if let Ok((_, got)) = format::decode(bytes, &named) {
            assert_eq!(got, payload);
        }
    }
});
