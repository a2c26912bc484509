//! A held sub-map as replication keeps it: its identity (id, geometry, content hash, chunk
//! count), always in memory, and its body, the chunks it is sent in (compressed cells),
//! either in memory or only in the [`SubmapArchive`] (evicted). Immutable: eviction and
//! reloading replace the whole `Arc<HeldSubmap>`, so a merge job holding the old one
//! keeps reading what it took.

use std::sync::Arc;

use meshslam_wire::chunking::reassemble;
use meshslam_wire::{ChunkError, Submap, SubmapChunk, SubmapGeometry, SubmapId, split};

use super::archive::{ArchiveError, SubmapArchive};

/// Why a held sub-map could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error(transparent)]
    Chunks(#[from] ChunkError),
    #[error(transparent)]
    Archive(#[from] ArchiveError),
}

#[derive(Debug)]
enum Body {
    /// Cut with this node's `chunk_bytes` (a received sub-map keeps the chunks it came in
    /// when they are cut the same way, which they are from the same code).
    Chunks(Vec<SubmapChunk>),
    /// Only for a sub-map that cannot be cut into chunks (not sent, kept whole, never
    /// evicted).
    Whole(Submap),
    /// Evicted: read back from the archive on demand.
    Archived(Arc<dyn SubmapArchive>),
}

/// See the module docs.
#[derive(Debug)]
pub struct HeldSubmap {
    id: SubmapId,
    geometry: SubmapGeometry,
    hash: [u8; 32],
    chunk_count: u16,
    body: Body,
}

/// Whether `chunks` are `0..n` of one sub-map cut at `chunk_bytes`.
pub(crate) fn cut_alike(chunks: &[SubmapChunk], chunk_bytes: usize) -> bool {
    !chunks.is_empty()
        && chunks.iter().zip(0u16..).all(|(k, i)| k.chunk_index == i)
        && chunks.split_last().is_some_and(|(last, rest)| {
            last.cells.len() <= chunk_bytes && rest.iter().all(|k| k.cells.len() == chunk_bytes)
        })
}

impl HeldSubmap {
    /// Cuts `submap` into chunks of `chunk_bytes` unless `received` already are.
    pub(super) fn new(
        submap: Submap,
        received: Option<Vec<SubmapChunk>>,
        chunk_bytes: usize,
    ) -> Self {
        let (id, geometry, hash) = (submap.id, submap.geometry(), submap.content_hash());
        let chunks = match received.filter(|c| cut_alike(c, chunk_bytes)) {
            Some(c) => Ok(c),
            None => split(&submap, chunk_bytes),
        };
        match chunks {
            Ok(chunks) => Self {
                id,
                geometry,
                hash,
                chunk_count: u16::try_from(chunks.len()).unwrap_or(u16::MAX),
                body: Body::Chunks(chunks),
            },
            Err(err) => {
                tracing::error!(%err, robot = %id.robot, seq = id.seq, "a held sub-map cannot be cut into chunks; not sent");
                Self {
                    id,
                    geometry,
                    hash,
                    chunk_count: 0,
                    body: Body::Whole(submap),
                }
            }
        }
    }

    /// A sub-map whose body is only in `archive` from the start (restored from the store
    /// without its cells); `chunk_count` as this node cuts it.
    pub(super) fn stored(
        id: SubmapId,
        geometry: SubmapGeometry,
        hash: [u8; 32],
        chunk_count: u16,
        archive: Arc<dyn SubmapArchive>,
    ) -> Self {
        Self {
            id,
            geometry,
            hash,
            chunk_count,
            body: Body::Archived(archive),
        }
    }

    /// The same sub-map with its body only in `archive`.
    pub(super) fn archived(&self, archive: Arc<dyn SubmapArchive>) -> Self {
        Self {
            id: self.id,
            geometry: self.geometry,
            hash: self.hash,
            chunk_count: self.chunk_count,
            body: Body::Archived(archive),
        }
    }

    /// The same sub-map back in memory from chunks read from the archive: they must be
    /// this sub-map's (id, content hash, count); cut another way they are checked by
    /// reassembly and cut again.
    pub(super) fn reloaded(
        &self,
        chunks: Vec<SubmapChunk>,
        chunk_bytes: usize,
    ) -> Result<Self, ArchiveError> {
        let damaged = |reason: String| ArchiveError::Damaged {
            id: self.id,
            reason,
        };
        if chunks
            .iter()
            .any(|c| c.submap != self.id || c.content_hash != self.hash)
        {
            return Err(damaged("holds another sub-map or content".into()));
        }
        if cut_alike(&chunks, chunk_bytes) && chunks.len() == usize::from(self.chunk_count) {
            return Ok(Self {
                body: Body::Chunks(chunks),
                ..self.archived_shell()
            });
        }
        let submap = reassemble(&chunks).map_err(|e| damaged(e.to_string()))?;
        let again = split(&submap, chunk_bytes).map_err(|e| damaged(e.to_string()))?;
        if again.len() != usize::from(self.chunk_count) {
            return Err(damaged(format!(
                "{} chunks, {} held",
                again.len(),
                self.chunk_count
            )));
        }
        Ok(Self {
            body: Body::Chunks(again),
            ..self.archived_shell()
        })
    }

    fn archived_shell(&self) -> Self {
        Self {
            id: self.id,
            geometry: self.geometry,
            hash: self.hash,
            chunk_count: self.chunk_count,
            body: Body::Chunks(Vec::new()),
        }
    }

    pub fn id(&self) -> SubmapId {
        self.id
    }

    pub fn geometry(&self) -> SubmapGeometry {
        self.geometry
    }

    /// The sub-map's content hash ([`Submap::content_hash`]).
    pub fn content_hash(&self) -> [u8; 32] {
        self.hash
    }

    /// How many chunks this node sends for it (0 when it could not be cut).
    pub fn chunk_count(&self) -> u16 {
        self.chunk_count
    }

    /// Whether the body is in memory (not only in the archive).
    pub fn is_resident(&self) -> bool {
        !matches!(self.body, Body::Archived(_))
    }

    /// Whether it may leave memory: its chunks are its body (not kept whole) and it is
    /// resident.
    pub(super) fn evictable(&self) -> bool {
        matches!(self.body, Body::Chunks(_))
    }

    /// The chunks in memory (empty when evicted or kept whole).
    pub fn chunks(&self) -> &[SubmapChunk] {
        match &self.body {
            Body::Chunks(c) => c,
            Body::Whole(_) | Body::Archived(_) => &[],
        }
    }

    /// The sub-map with its cells (inflated from the chunks, read back from the archive
    /// when evicted; checked against the hash).
    pub fn decode(&self) -> Result<Submap, DecodeError> {
        let submap = match &self.body {
            Body::Whole(s) => return Ok(s.clone()),
            Body::Chunks(c) => reassemble(c)?,
            Body::Archived(archive) => reassemble(&archive.load(self.id)?)?,
        };
        if submap.id != self.id || submap.content_hash() != self.hash {
            return Err(ArchiveError::Damaged {
                id: self.id,
                reason: "holds another sub-map or content".into(),
            }
            .into());
        }
        Ok(submap)
    }

    /// Heap bytes of the body in memory (chunks, or the cells of a sub-map kept whole;
    /// nothing once evicted).
    pub fn heap_bytes(&self) -> u64 {
        let bytes = match &self.body {
            Body::Chunks(c) => c
                .iter()
                .map(|c| c.cells.capacity() + std::mem::size_of::<SubmapChunk>())
                .sum(),
            Body::Whole(s) => s.log_odds().len(),
            Body::Archived(_) => 0,
        };
        bytes as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::replication::tests::wire_submap;
    use meshslam_wire::chunking::DEFAULT_CHUNK_BYTES;

    #[test]
    fn held_submaps_keep_the_chunks_and_decode_to_the_original() {
        let s = wire_submap(1, 3, 2);
        let bytes = DEFAULT_CHUNK_BYTES;
        let cut = split(&s, bytes).unwrap();
        let h = HeldSubmap::new(s.clone(), None, bytes);
        assert_eq!(h.decode().unwrap(), s);
        assert_eq!((h.id(), h.content_hash()), (s.id, s.content_hash()));
        assert_eq!(h.chunks(), &cut[..]);
        // Received chunks cut alike are kept; cut another way, they are cut again.
        let r = HeldSubmap::new(s.clone(), Some(cut.clone()), bytes);
        assert_eq!(r.chunks(), &cut[..]);
        let r = HeldSubmap::new(s.clone(), Some(split(&s, 1000).unwrap()), bytes);
        assert_eq!(r.chunks(), &cut[..]);
        // Damaged or short chunks: an error, not a panic.
        let mut bad = HeldSubmap::new(s.clone(), None, bytes);
        let Body::Chunks(chunks) = &mut bad.body else {
            panic!("not chunks")
        };
        chunks[0].cells[3] ^= 0x40;
        assert!(bad.decode().is_err());
        let Body::Chunks(chunks) = &mut bad.body else {
            panic!("not chunks")
        };
        chunks.pop();
        assert!(bad.decode().is_err());
        let Body::Chunks(chunks) = &mut bad.body else {
            panic!("not chunks")
        };
        chunks.clear();
        assert!(bad.decode().is_err());
        // A sub-map that cannot be cut is kept whole (and not sent).
        let w = HeldSubmap::new(s.clone(), None, 0);
        assert!(w.chunks().is_empty());
        assert_eq!(w.decode().unwrap(), s);
        // A copy costs its compressed size: a mostly unknown sub-map with a wall.
        let mut cells = vec![0i8; 300 * 200];
        for (i, c) in cells.iter_mut().enumerate().filter(|(i, _)| i % 300 == 150) {
            *c = if i % 7 == 0 { 40 } else { -20 };
        }
        let sparse = Submap::new(s.id, s.geometry(), cells).unwrap();
        let h = HeldSubmap::new(sparse.clone(), None, bytes);
        assert!(
            h.heap_bytes() * 20 < sparse.log_odds().len() as u64,
            "{}",
            h.heap_bytes()
        );
        assert_eq!(h.decode().unwrap(), sparse);
    }
}
