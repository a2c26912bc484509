//! Where a held sub-map's chunks go when they leave memory: the node's durable store,
//! behind a trait so the node stays free of I/O decisions (the agent plugs in its on-disk
//! store, `crate::store::StoreReader`; the simulator's soak the same store in a folder per
//! robot). Without an archive nothing is ever evicted.

use std::fmt;

use meshslam_wire::{SubmapChunk, SubmapGeometry, SubmapId};

/// Why an archived sub-map could not be read back.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ArchiveError {
    /// Not (or no longer) in the archive.
    #[error("sub-map robot {robot} seq {seq} is not in the store", robot = .0.robot, seq = .0.seq)]
    Missing(SubmapId),
    /// Its entry failed a check (checksum, framing, another sub-map, another content); the
    /// archive no longer lists it.
    #[error("sub-map robot {robot} seq {seq}: damaged store entry ({reason})", robot = .id.robot, seq = .id.seq)]
    Damaged { id: SubmapId, reason: String },
    /// The store could not be read (I/O); the entry may still be good.
    #[error("sub-map robot {robot} seq {seq}: store read failed ({reason})", robot = .id.robot, seq = .id.seq)]
    Io { id: SubmapId, reason: String },
}

/// A durable store of finished sub-maps, read back on demand (see the module docs).
/// Implementations are shared between the node, the merge thread and the store's writer,
/// hence `Send + Sync`; every method must be cheap except [`Self::load`] (one file read).
pub trait SubmapArchive: Send + Sync + fmt::Debug {
    /// Whether `id` is durably stored, so its chunks may leave memory.
    fn is_stored(&self, id: SubmapId) -> bool;

    /// The stored chunks of `id`, checked against the entry's checksum (the caller checks
    /// that they are the sub-map it holds).
    fn load(&self, id: SubmapId) -> Result<Vec<SubmapChunk>, ArchiveError>;

    /// Sub-maps whose entry a read found damaged since the last call (no longer stored):
    /// the node fetches them again from a peer.
    fn take_damaged(&self) -> Vec<SubmapId>;
}

/// A sub-map the archive holds, as read back at start: its identity only (the entry was
/// decoded and checked against its content hash, then its cells dropped), so restoring a
/// store costs an index entry per sub-map, not its body ([`super::Replication::restore_stored`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredSubmap {
    pub id: SubmapId,
    pub geometry: SubmapGeometry,
    pub content_hash: [u8; 32],
    /// How many chunks the entry holds, and the cut they share when it is a regular one
    /// (every chunk but the last this many cell bytes; `None`: cut some other way).
    pub chunk_count: u16,
    pub chunk_bytes: Option<usize>,
}
