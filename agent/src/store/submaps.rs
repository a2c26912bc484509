//! What the store holds per sub-map: its chunks as wire envelopes (`u32` little-endian
//! length, then the encoded [`SubmapChunk`] envelope, repeated), so a stored sub-map is
//! read back with the wire crate's checks and its content hash verified on reassembly.

use meshslam_wire::chunking::DEFAULT_CHUNK_BYTES;
use meshslam_wire::{Envelope, NodeId, Submap, SubmapChunk, decode, encode, reassemble, split};

use super::EntryKey;

/// Why a stored payload is not a sub-map.
#[derive(Debug, thiserror::Error)]
pub enum PayloadError {
    #[error("cannot cut the sub-map into chunks: {0}")]
    Chunk(#[from] meshslam_wire::ChunkError),
    #[error("cannot encode or decode a chunk: {0}")]
    Wire(#[from] meshslam_wire::WireError),
    #[error("truncated payload at byte {0}")]
    Truncated(usize),
}

/// The store key of a sub-map.
pub fn key_of(submap: &Submap) -> EntryKey {
    EntryKey {
        robot: u32::from(submap.id.robot.0),
        index: submap.id.seq,
    }
}

/// The sub-map as a store payload.
pub fn to_payload(submap: &Submap) -> Result<Vec<u8>, PayloadError> {
    let mut out = Vec::new();
    for chunk in split(submap, DEFAULT_CHUNK_BYTES)? {
        let stamp = u64::from(chunk.chunk_index);
        let bytes = encode(&Envelope::new(
            NodeId::Robot(submap.id.robot),
            0,
            stamp,
            chunk,
        ))?;
        let len = u32::try_from(bytes.len()).unwrap_or(u32::MAX);
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&bytes);
    }
    Ok(out)
}

/// A store payload back as a sub-map (every chunk decoded and checked, hash verified).
pub fn from_payload(payload: &[u8]) -> Result<Submap, PayloadError> {
    Ok(reassemble(&chunks_from_payload(payload)?)?)
}

/// A store payload back as its chunks (every envelope decoded and checked; the cells are
/// not inflated: [`reassemble`] verifies the content hash).
pub fn chunks_from_payload(payload: &[u8]) -> Result<Vec<SubmapChunk>, PayloadError> {
    let mut chunks: Vec<SubmapChunk> = Vec::new();
    let mut at = 0;
    while at < payload.len() {
        let len_bytes: [u8; 4] = payload
            .get(at..at + 4)
            .and_then(|b| b.try_into().ok())
            .ok_or(PayloadError::Truncated(at))?;
        let len = u32::from_le_bytes(len_bytes) as usize;
        let body = payload
            .get(at + 4..at + 4 + len)
            .ok_or(PayloadError::Truncated(at))?;
        chunks.push(decode::<SubmapChunk>(body)?.payload);
        at += 4 + len;
    }
    if chunks.is_empty() {
        return Err(PayloadError::Truncated(0));
    }
    Ok(chunks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_round_trips_and_truncation_is_caught() {
        let s = meshslam_wire::samples::submap_10k();
        let p = to_payload(&s).unwrap();
        assert_eq!(from_payload(&p).unwrap(), s);
        assert!(from_payload(&p[..p.len() - 1]).is_err());
        assert_eq!(key_of(&s).index, s.id.seq);
    }
}
