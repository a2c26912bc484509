//! The one error type of the wire crate.

use crate::envelope::MessageKind;

/// Everything that can go wrong building, encoding, decoding or parsing wire data.
///
/// Decoding never panics: every malformed input maps to one of these variants.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    /// The message is larger than [`crate::MAX_MESSAGE_BYTES`] (checked before parsing).
    #[error("message of {len} bytes exceeds the {max}-byte limit")]
    Oversize { len: usize, max: usize },
    /// The envelope's protocol version is not one this build understands.
    #[error("unknown protocol version {0} (this build speaks {v})", v = crate::PROTOCOL_VERSION)]
    UnknownVersion(u16),
    /// The envelope's kind byte is not a known [`MessageKind`].
    #[error("unknown message kind {0}")]
    UnknownKind(u8),
    /// The envelope holds a different message type than the caller asked for.
    #[error("expected a {expected:?} message, found {found:?}")]
    WrongKind {
        expected: MessageKind,
        found: MessageKind,
    },
    /// The payload decoded but bytes were left over after it.
    #[error("{0} trailing bytes after the payload")]
    TrailingBytes(usize),
    /// The bytes are not a valid postcard encoding of the expected shape.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// A field decoded but its value is not allowed (NaN, out of range, too long, ...).
    #[error("invalid field `{field}`: {reason}")]
    InvalidField { field: &'static str, reason: String },
    /// A mission name that cannot be used in key expressions.
    #[error("invalid mission id {name:?}: {reason}")]
    InvalidMission { name: String, reason: &'static str },
    /// A key expression that is not one of meshslam's shapes.
    #[error("invalid key expression {key:?}: {reason}")]
    InvalidKey { key: String, reason: String },
    /// A sub-map could not be split or reassembled.
    #[error("sub-map chunking: {0}")]
    Chunk(#[from] ChunkError),
    /// COBS framing is broken (for serial radio links).
    #[error("COBS framing: {0}")]
    Framing(String),
}

impl WireError {
    pub(crate) fn invalid(field: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidField {
            field,
            reason: reason.into(),
        }
    }
}

impl From<postcard::Error> for WireError {
    fn from(e: postcard::Error) -> Self {
        Self::Malformed(e.to_string())
    }
}

/// Why a set of sub-map chunks does not reassemble into the sub-map they claim to be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ChunkError {
    /// No chunk was given.
    #[error("no chunks")]
    Empty,
    /// `chunk_index >= chunk_count`.
    #[error("chunk index {index} out of range for {count} chunks")]
    IndexOutOfRange { index: u16, count: u16 },
    /// A chunk describes a different sub-map (id, geometry, count or hash) than the first.
    #[error("chunk {index} disagrees with the others on `{field}`")]
    Inconsistent { index: u16, field: &'static str },
    /// The same index was given twice (in a batch reassembly).
    #[error("chunk {index} given twice")]
    Duplicate { index: u16 },
    /// The same index arrived twice with different cell bytes.
    #[error("chunk {index} arrived twice with different content")]
    ConflictingDuplicate { index: u16 },
    /// Some chunks are missing.
    #[error("{} of {count} chunks missing (first missing: {first})", missing)]
    Missing {
        missing: usize,
        count: u16,
        first: u16,
    },
    /// The compressed cells do not inflate to `width * height` bytes.
    #[error("cells do not decompress: {0}")]
    Decompress(String),
    /// The reassembled sub-map's SHA-256 does not match `content_hash`.
    #[error("content hash mismatch: the chunks are corrupt or from different sub-maps")]
    HashMismatch,
    /// The split would need more than `u16::MAX` chunks or the chunk size is not allowed.
    #[error("cannot split: {0}")]
    Split(String),
    /// The sub-map's own fields are invalid.
    #[error("invalid sub-map: {0}")]
    InvalidSubmap(String),
}
