//! The on-disk format of one store entry (`objects/<sha256 hex>.smap`):
//!
//! ```text
//! magic   8 bytes  "MSSTORE2"
//! robot   u32 LE   producing robot
//! index   u32 LE   sub-map index within that robot
//! length  u64 LE   payload bytes
//! payload length bytes (the encoded sub-map, opaque to the store)
//! digest  32 bytes SHA-256 of header and payload (a flipped key byte is caught too)
//! ```
//!
//! The file name is the SHA-256 of the payload alone (the content hash replication uses).
//! An entry is valid only when the file is exactly that long, the magic matches, the
//! trailer matches header and payload, and the payload hashes to the file name.
//! `MSSTORE1` files (written before the header was covered: trailer = payload hash) are
//! still read.

use sha2::{Digest, Sha256};

pub const MAGIC: &[u8; 8] = b"MSSTORE2";
/// The first format, whose trailer covered the payload only.
pub const MAGIC_V1: &[u8; 8] = b"MSSTORE1";
pub const HEADER_LEN: usize = 8 + 4 + 4 + 8;
pub const DIGEST_LEN: usize = 32;

/// Which sub-map an entry holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EntryKey {
    pub robot: u32,
    pub index: u32,
}

/// SHA-256 of a payload.
#[must_use]
pub fn content_hash(payload: &[u8]) -> [u8; 32] {
    Sha256::digest(payload).into()
}

/// Lowercase hex of a hash (the file name stem).
#[must_use]
pub fn hex(hash: &[u8; 32]) -> String {
    hash.iter().map(|b| format!("{b:02x}")).collect()
}

/// Parses a 64-character lowercase hex stem.
#[must_use]
pub fn parse_hex(stem: &str) -> Option<[u8; 32]> {
    if stem.len() != 64
        || !stem
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, byte) in out.iter_mut().enumerate() {
        *byte = u8::from_str_radix(stem.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// The bytes of an entry file (`hash` is the payload's [`content_hash`], the file name).
#[must_use]
pub fn encode(key: EntryKey, payload: &[u8], hash: &[u8; 32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + DIGEST_LEN);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&key.robot.to_le_bytes());
    out.extend_from_slice(&key.index.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    let digest: [u8; 32] = Sha256::digest(&out).into();
    debug_assert_eq!(*hash, content_hash(payload));
    out.extend_from_slice(&digest);
    out
}

/// Why an entry file is not valid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FormatError {
    #[error("file is {0} bytes, shorter than an entry header")]
    Short(usize),
    #[error("bad magic (not a meshslam store entry)")]
    Magic,
    #[error("length field says {expected} payload bytes but the file holds {actual}")]
    Length { expected: u64, actual: usize },
    #[error("payload checksum mismatch (stored {stored}, computed {computed})")]
    Checksum { stored: String, computed: String },
    #[error("file name says {named} but the payload hashes to {computed}")]
    Name { named: String, computed: String },
}

/// Key and payload of a valid entry whose file name stem is `named`.
pub fn decode(bytes: &[u8], named: &[u8; 32]) -> Result<(EntryKey, Vec<u8>), FormatError> {
    if bytes.len() < HEADER_LEN + DIGEST_LEN {
        return Err(FormatError::Short(bytes.len()));
    }
    let v1 = &bytes[..8] == MAGIC_V1;
    if &bytes[..8] != MAGIC && !v1 {
        return Err(FormatError::Magic);
    }
    let u32_at = |at: usize| {
        let mut b = [0u8; 4];
        b.copy_from_slice(&bytes[at..at + 4]);
        u32::from_le_bytes(b)
    };
    let key = EntryKey {
        robot: u32_at(8),
        index: u32_at(12),
    };
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[16..24]);
    let expected = u64::from_le_bytes(len);
    let actual = bytes.len() - HEADER_LEN - DIGEST_LEN;
    if expected != actual as u64 {
        return Err(FormatError::Length { expected, actual });
    }
    let payload = &bytes[HEADER_LEN..HEADER_LEN + actual];
    let mut stored = [0u8; 32];
    stored.copy_from_slice(&bytes[HEADER_LEN + actual..]);
    let computed = content_hash(payload);
    let covered: [u8; 32] = if v1 {
        computed
    } else {
        Sha256::digest(&bytes[..HEADER_LEN + actual]).into()
    };
    if stored != covered {
        return Err(FormatError::Checksum {
            stored: hex(&stored),
            computed: hex(&covered),
        });
    }
    if *named != computed {
        return Err(FormatError::Name {
            named: hex(named),
            computed: hex(&computed),
        });
    }
    Ok((key, payload.to_vec()))
}

/// The key of a (possibly damaged) entry, when its header is still readable.
#[must_use]
pub fn peek_key(bytes: &[u8]) -> Option<EntryKey> {
    if bytes.len() < 16 || (&bytes[..8] != MAGIC && &bytes[..8] != MAGIC_V1) {
        return None;
    }
    let mut r = [0u8; 4];
    let mut i = [0u8; 4];
    r.copy_from_slice(&bytes[8..12]);
    i.copy_from_slice(&bytes[12..16]);
    Some(EntryKey {
        robot: u32::from_le_bytes(r),
        index: u32::from_le_bytes(i),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_every_damage_is_named() {
        let key = EntryKey { robot: 2, index: 7 };
        let payload = b"sub-map bytes".to_vec();
        let hash = content_hash(&payload);
        let bytes = encode(key, &payload, &hash);
        assert_eq!(decode(&bytes, &hash), Ok((key, payload.clone())));
        assert_eq!(parse_hex(&hex(&hash)), Some(hash));
        assert!(matches!(
            decode(&bytes[..10], &hash),
            Err(FormatError::Short(10))
        ));
        let mut flipped = bytes.clone();
        flipped[HEADER_LEN + 3] ^= 0x40;
        assert!(matches!(
            decode(&flipped, &hash),
            Err(FormatError::Checksum { .. })
        ));
        let mut truncated = bytes.clone();
        truncated.truncate(bytes.len() - 5);
        assert!(matches!(
            decode(&truncated, &hash),
            Err(FormatError::Length { .. })
        ));
        let mut magic = bytes.clone();
        magic[0] = b'X';
        assert_eq!(decode(&magic, &hash), Err(FormatError::Magic));
        assert!(matches!(
            decode(&bytes, &[0u8; 32]),
            Err(FormatError::Name { .. })
        ));
        assert_eq!(peek_key(&truncated), Some(key));
        assert_eq!(parse_hex("zz"), None);
        // The header is covered too: a flipped key byte is caught.
        let mut key_flip = bytes.clone();
        key_flip[12] ^= 0x01;
        assert!(matches!(
            decode(&key_flip, &hash),
            Err(FormatError::Checksum { .. })
        ));
    }

    #[test]
    fn first_format_entries_are_still_read() {
        let key = EntryKey { robot: 1, index: 3 };
        let payload = b"old entry".to_vec();
        let hash = content_hash(&payload);
        let mut v1 = Vec::new();
        v1.extend_from_slice(MAGIC_V1);
        v1.extend_from_slice(&key.robot.to_le_bytes());
        v1.extend_from_slice(&key.index.to_le_bytes());
        v1.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        v1.extend_from_slice(&payload);
        v1.extend_from_slice(&hash);
        assert_eq!(decode(&v1, &hash), Ok((key, payload)));
        let mut flipped = v1.clone();
        flipped[HEADER_LEN] ^= 0x01;
        assert!(decode(&flipped, &hash).is_err());
    }
}
