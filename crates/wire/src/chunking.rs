//! Sub-maps on the wire: quantised log-odds cells and the endpoint means of the occupied
//! cells, deflate-compressed, content-addressed, split into bounded chunks and put back
//! together with every check a lossy mesh needs.
//!
//! The compressed stream is the `width * height` cells (`i8` steps of [`LOG_ODDS_STEP`],
//! row-major) followed by the hit offsets: one `[i8; 2]` per cell with a positive step, in
//! row-major order, the endpoint mean's offset from the cell centre in `resolution / 254`
//! (`[-128, -128]`: none), or no offsets at all. This is the finished sub-map's exact form
//! (`meshslam_slam::submap::FinishedCells`): every node rebuilds the producer's grid from it
//! bit for bit.
//!
//! Compression is raw DEFLATE from `miniz_oxide` (pure Rust, maintained alongside
//! `flate2`, used by std's backtraces): sub-maps are mostly unknown (runs of 0) with thin
//! walls, which LZ77 handles and Huffman coding then squeezes further than LZ4 would; on
//! a radio link bytes cost far more than the microseconds deflate takes.

use sha2::{Digest, Sha256};

use crate::error::ChunkError;
use crate::msg::submap::{MAX_CHUNK_CELL_BYTES, SubmapChunk, SubmapGeometry, SubmapId};

/// Log-odds of one quantisation step: cells carry `round(log_odds / LOG_ODDS_STEP)` as
/// `i8`, so ±127 steps = ±6.35 (probabilities 0.0017..0.9983). `0` is "unknown" (p = 0.5).
pub const LOG_ODDS_STEP: f32 = 0.05;
/// Chunk size used by producers unless they know better: fits one Zenoh batch comfortably.
pub const DEFAULT_CHUNK_BYTES: usize = 8 * 1024;
/// DEFLATE level: 6 is zlib's default balance of ratio and speed.
const DEFLATE_LEVEL: u8 = 6;
const HASH_DOMAIN: &[u8] = b"meshslam-submap-v1\0";

/// Quantises a log-odds value (saturating at ±127 steps; NaN becomes unknown).
pub fn quantise_log_odds(log_odds: f32) -> i8 {
    // `as` saturates and maps NaN to 0, which is exactly what we want here.
    (log_odds / LOG_ODDS_STEP).round() as i8
}

pub fn dequantise_log_odds(q: i8) -> f32 {
    f32::from(q) * LOG_ODDS_STEP
}

/// Largest compressed stream a grid of `cells` may have: cells and hit offsets (at most 3
/// bytes a cell) at DEFLATE's stored-block worst case (5 bytes per 65 535-byte block) plus
/// slack.
pub fn max_compressed_len(cells: u64) -> u64 {
    let raw = max_raw_len(cells);
    raw + 5 * (raw / 65_535 + 1) + 64
}

/// Largest uncompressed stream of a grid of `cells`: every cell occupied, with an offset.
pub fn max_raw_len(cells: u64) -> u64 {
    cells.saturating_mul(3)
}

/// A finished sub-map as a DTO: immutable, identified by its content hash.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Submap {
    pub id: SubmapId,
    geometry: GeometryBits,
    log_odds: Vec<i8>,
    /// One per cell with a positive step, row-major, or empty (see the module docs).
    hit_offsets: Vec<[i8; 2]>,
}

/// `SubmapGeometry` with `Eq`/`Hash` (floats compared by bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct GeometryBits([u32; 8]);

impl From<SubmapGeometry> for GeometryBits {
    fn from(g: SubmapGeometry) -> Self {
        Self([
            g.anchor_x_m.to_bits(),
            g.anchor_y_m.to_bits(),
            g.anchor_theta_rad.to_bits(),
            g.origin_x_m.to_bits(),
            g.origin_y_m.to_bits(),
            g.resolution_m.to_bits(),
            g.width,
            g.height,
        ])
    }
}

impl From<GeometryBits> for SubmapGeometry {
    fn from(b: GeometryBits) -> Self {
        let [ax, ay, at, ox, oy, r, width, height] = b.0;
        SubmapGeometry {
            anchor_x_m: f32::from_bits(ax),
            anchor_y_m: f32::from_bits(ay),
            anchor_theta_rad: f32::from_bits(at),
            origin_x_m: f32::from_bits(ox),
            origin_y_m: f32::from_bits(oy),
            resolution_m: f32::from_bits(r),
            width,
            height,
        }
    }
}

impl Submap {
    /// `log_odds` is row-major, `geometry.width * geometry.height` cells, quantised with
    /// [`quantise_log_odds`].
    pub fn new(
        id: SubmapId,
        geometry: SubmapGeometry,
        log_odds: Vec<i8>,
    ) -> Result<Self, ChunkError> {
        geometry
            .validate()
            .map_err(|e| ChunkError::InvalidSubmap(e.to_string()))?;
        if log_odds.len() as u64 != geometry.cell_count() {
            return Err(ChunkError::InvalidSubmap(format!(
                "{} cells for a {}x{} grid",
                log_odds.len(),
                geometry.width,
                geometry.height
            )));
        }
        Ok(Self {
            id,
            geometry: geometry.into(),
            log_odds,
            hit_offsets: Vec::new(),
        })
    }

    /// [`Self::new`] with the endpoint means' offsets: one per cell with a positive step,
    /// row-major (or none).
    pub fn with_hit_offsets(
        id: SubmapId,
        geometry: SubmapGeometry,
        log_odds: Vec<i8>,
        hit_offsets: Vec<[i8; 2]>,
    ) -> Result<Self, ChunkError> {
        let mut s = Self::new(id, geometry, log_odds)?;
        check_offsets(&s.log_odds, hit_offsets.len())?;
        s.hit_offsets = hit_offsets;
        Ok(s)
    }

    pub fn geometry(&self) -> SubmapGeometry {
        self.geometry.into()
    }

    /// Row-major quantised log-odds.
    pub fn log_odds(&self) -> &[i8] {
        &self.log_odds
    }

    pub fn into_log_odds(self) -> Vec<i8> {
        self.log_odds
    }

    /// The endpoint means' offsets: one per cell with a positive step, row-major, or none.
    pub fn hit_offsets(&self) -> &[[i8; 2]] {
        &self.hit_offsets
    }

    /// The cells and the offsets as the compressed stream carries them, uncompressed.
    fn raw(&self) -> Vec<u8> {
        let mut raw = cells_as_bytes(&self.log_odds);
        raw.reserve(2 * self.hit_offsets.len());
        for o in &self.hit_offsets {
            raw.extend(o.iter().map(|c| c.to_ne_bytes()[0]));
        }
        raw
    }

    /// SHA-256 over a domain tag, the id, the geometry (little-endian, floats by bits) and
    /// the uncompressed stream (cells, then the offsets, if any): the same sub-map has the
    /// same hash whatever compressor produced its chunks.
    pub fn content_hash(&self) -> [u8; 32] {
        let mut h = Sha256::new();
        h.update(HASH_DOMAIN);
        h.update(self.id.robot.0.to_le_bytes());
        h.update(self.id.seq.to_le_bytes());
        for word in self.geometry.0 {
            h.update(word.to_le_bytes());
        }
        h.update(self.raw());
        h.finalize().into()
    }

    /// The raw-DEFLATE stream of the cells and offsets (what the chunks carry,
    /// concatenated).
    pub fn compress(&self) -> Vec<u8> {
        miniz_oxide::deflate::compress_to_vec(&self.raw(), DEFLATE_LEVEL)
    }
}

/// `offsets` hit offsets for these cells: none, or one per cell with a positive step.
fn check_offsets(log_odds: &[i8], offsets: usize) -> Result<(), ChunkError> {
    let occupied = log_odds.iter().filter(|&&q| q > 0).count();
    if offsets != 0 && offsets != occupied {
        return Err(ChunkError::InvalidSubmap(format!(
            "{offsets} hit offsets for {occupied} occupied cells"
        )));
    }
    Ok(())
}

fn cells_as_bytes(cells: &[i8]) -> Vec<u8> {
    cells.iter().map(|&c| c.to_ne_bytes()[0]).collect()
}

/// Splits a sub-map into chunks of at most `max_chunk_bytes` compressed cell bytes each.
pub fn split(submap: &Submap, max_chunk_bytes: usize) -> Result<Vec<SubmapChunk>, ChunkError> {
    if max_chunk_bytes == 0 || max_chunk_bytes > MAX_CHUNK_CELL_BYTES {
        return Err(ChunkError::Split(format!(
            "chunk size {max_chunk_bytes} is not in 1..={MAX_CHUNK_CELL_BYTES}"
        )));
    }
    let compressed = submap.compress();
    let compressed_len = u32::try_from(compressed.len())
        .map_err(|_| ChunkError::Split("compressed sub-map over 4 GiB".to_owned()))?;
    let chunk_count = u16::try_from(compressed.len().div_ceil(max_chunk_bytes))
        .map_err(|_| ChunkError::Split(format!("more than {} chunks", u16::MAX)))?;
    let content_hash = submap.content_hash();
    let geometry = submap.geometry();
    Ok(compressed
        .chunks(max_chunk_bytes)
        .zip(0u16..)
        .map(|(cells, chunk_index)| SubmapChunk {
            submap: submap.id,
            geometry,
            chunk_index,
            chunk_count,
            compressed_len,
            content_hash,
            cells: cells.to_vec(),
        })
        .collect())
}

/// Reassembles a complete set of chunks (any order). Strict: a repeated index is an error.
pub fn reassemble(chunks: &[SubmapChunk]) -> Result<Submap, ChunkError> {
    let first = chunks.first().ok_or(ChunkError::Empty)?;
    let mut asm = Assembler::new(first)?;
    for c in chunks {
        if asm.insert(c.clone())? == Insert::Duplicate {
            return Err(ChunkError::Duplicate {
                index: c.chunk_index,
            });
        }
    }
    asm.finish()
}

/// What [`Assembler::insert`] did with a chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Insert {
    /// New chunk stored; more are needed.
    Stored,
    /// New chunk stored; all chunks are present, call [`Assembler::finish`].
    Complete,
    /// An identical copy of a chunk already held (a re-send): ignored.
    Duplicate,
}

/// Collects the chunks of one sub-map as they arrive, in any order, with re-sends.
#[derive(Debug, Clone)]
pub struct Assembler {
    submap: SubmapId,
    geometry: GeometryBits,
    chunk_count: u16,
    compressed_len: u32,
    content_hash: [u8; 32],
    parts: Vec<Option<Vec<u8>>>,
    held: u16,
    held_bytes: u64,
}

impl Assembler {
    /// Starts an assembly for the sub-map `first` belongs to (`first` is not inserted).
    pub fn new(first: &SubmapChunk) -> Result<Self, ChunkError> {
        first
            .geometry
            .validate()
            .map_err(|e| ChunkError::InvalidSubmap(e.to_string()))?;
        if first.chunk_count == 0 {
            return Err(ChunkError::IndexOutOfRange {
                index: first.chunk_index,
                count: 0,
            });
        }
        if u64::from(first.compressed_len) > max_compressed_len(first.geometry.cell_count()) {
            return Err(ChunkError::InvalidSubmap(format!(
                "compressed_len {} is impossible for {} cells",
                first.compressed_len,
                first.geometry.cell_count()
            )));
        }
        if u32::from(first.chunk_count) > first.compressed_len {
            return Err(ChunkError::InvalidSubmap(format!(
                "{} chunks for {} bytes",
                first.chunk_count, first.compressed_len
            )));
        }
        Ok(Self {
            submap: first.submap,
            geometry: first.geometry.into(),
            chunk_count: first.chunk_count,
            compressed_len: first.compressed_len,
            content_hash: first.content_hash,
            parts: vec![None; usize::from(first.chunk_count)],
            held: 0,
            held_bytes: 0,
        })
    }

    pub fn submap(&self) -> SubmapId {
        self.submap
    }

    pub fn content_hash(&self) -> [u8; 32] {
        self.content_hash
    }

    /// Indexes still missing, ascending.
    pub fn missing(&self) -> Vec<u16> {
        (0..self.chunk_count)
            .filter(|&i| self.parts.get(usize::from(i)).is_some_and(Option::is_none))
            .collect()
    }

    pub fn is_complete(&self) -> bool {
        self.held == self.chunk_count
    }

    pub fn insert(&mut self, chunk: SubmapChunk) -> Result<Insert, ChunkError> {
        let index = chunk.chunk_index;
        let inconsistent = |field| ChunkError::Inconsistent { index, field };
        if chunk.submap != self.submap {
            return Err(inconsistent("submap"));
        }
        if GeometryBits::from(chunk.geometry) != self.geometry {
            return Err(inconsistent("geometry"));
        }
        if chunk.chunk_count != self.chunk_count {
            return Err(inconsistent("chunk_count"));
        }
        if chunk.compressed_len != self.compressed_len {
            return Err(inconsistent("compressed_len"));
        }
        if chunk.content_hash != self.content_hash {
            return Err(inconsistent("content_hash"));
        }
        let slot = self
            .parts
            .get_mut(usize::from(index))
            .ok_or(ChunkError::IndexOutOfRange {
                index,
                count: self.chunk_count,
            })?;
        if let Some(held) = slot {
            return if *held == chunk.cells {
                Ok(Insert::Duplicate)
            } else {
                Err(ChunkError::ConflictingDuplicate { index })
            };
        }
        let bytes = chunk.cells.len() as u64;
        if chunk.cells.is_empty() || self.held_bytes + bytes > u64::from(self.compressed_len) {
            return Err(inconsistent("cells"));
        }
        *slot = Some(chunk.cells);
        self.held += 1;
        self.held_bytes += bytes;
        Ok(if self.is_complete() {
            Insert::Complete
        } else {
            Insert::Stored
        })
    }

    /// [`Self::finish`], also giving back the chunks as they arrived (in index order), for
    /// a holder that keeps the compressed form.
    pub fn finish_with_chunks(self) -> Result<(Submap, Vec<SubmapChunk>), ChunkError> {
        let geometry = SubmapGeometry::from(self.geometry);
        let chunks = self
            .parts
            .iter()
            .zip(0u16..)
            .filter_map(|(part, chunk_index)| {
                part.as_ref().map(|cells| SubmapChunk {
                    submap: self.submap,
                    geometry,
                    chunk_index,
                    chunk_count: self.chunk_count,
                    compressed_len: self.compressed_len,
                    content_hash: self.content_hash,
                    cells: cells.clone(),
                })
            })
            .collect();
        Ok((self.finish()?, chunks))
    }

    /// Concatenates, inflates and checks the hash.
    pub fn finish(self) -> Result<Submap, ChunkError> {
        if !self.is_complete() {
            let missing = self.missing();
            return Err(ChunkError::Missing {
                missing: missing.len(),
                count: self.chunk_count,
                first: missing.first().copied().unwrap_or(0),
            });
        }
        if self.held_bytes != u64::from(self.compressed_len) {
            return Err(ChunkError::Inconsistent {
                index: self.chunk_count - 1,
                field: "compressed_len",
            });
        }
        let compressed: Vec<u8> = self.parts.into_iter().flatten().flatten().collect();
        let geometry = SubmapGeometry::from(self.geometry);
        let cells = usize::try_from(geometry.cell_count())
            .map_err(|_| ChunkError::InvalidSubmap("grid too large".to_owned()))?;
        let limit = usize::try_from(max_raw_len(geometry.cell_count()))
            .map_err(|_| ChunkError::InvalidSubmap("grid too large".to_owned()))?;
        let mut raw = miniz_oxide::inflate::decompress_to_vec_with_limit(&compressed, limit)
            .map_err(|e| ChunkError::Decompress(format!("{:?}", e.status)))?;
        if raw.len() < cells || (raw.len() - cells) % 2 != 0 {
            return Err(ChunkError::Decompress(format!(
                "{} bytes for {cells} cells",
                raw.len()
            )));
        }
        let tail = raw.split_off(cells);
        let log_odds: Vec<i8> = raw.into_iter().map(|b| i8::from_ne_bytes([b])).collect();
        let hit_offsets: Vec<[i8; 2]> = tail
            .chunks_exact(2)
            .map(|p| [i8::from_ne_bytes([p[0]]), i8::from_ne_bytes([p[1]])])
            .collect();
        check_offsets(&log_odds, hit_offsets.len())
            .map_err(|e| ChunkError::Decompress(e.to_string()))?;
        let submap = Submap {
            id: self.submap,
            geometry: self.geometry,
            log_odds,
            hit_offsets,
        };
        if submap.content_hash() != self.content_hash {
            return Err(ChunkError::HashMismatch);
        }
        Ok(submap)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples;

    fn chunks(n_bytes: usize) -> (Submap, Vec<SubmapChunk>) {
        let sm = samples::submap_10k();
        let chunks = split(&sm, n_bytes).unwrap();
        (sm, chunks)
    }

    #[test]
    fn split_and_reassemble_in_any_order() {
        let (sm, mut cs) = chunks(97);
        assert!(cs.len() > 3);
        assert!(cs.iter().all(|c| c.cells.len() <= 97));
        assert_eq!(reassemble(&cs).unwrap(), sm);
        cs.reverse();
        cs.swap(0, 2);
        assert_eq!(reassemble(&cs).unwrap(), sm);
        // One chunk when it all fits.
        let (sm, one) = chunks(DEFAULT_CHUNK_BYTES);
        assert_eq!(one.len(), 1);
        assert_eq!(reassemble(&one).unwrap(), sm);
    }

    #[test]
    fn missing_chunks_are_reported() {
        let (_, mut cs) = chunks(97);
        let n = cs.len() as u16;
        cs.remove(2);
        cs.remove(0);
        assert_eq!(
            reassemble(&cs),
            Err(ChunkError::Missing {
                missing: 2,
                count: n,
                first: 0
            })
        );
        let mut asm = Assembler::new(&cs[0]).unwrap();
        for c in &cs {
            asm.insert(c.clone()).unwrap();
        }
        assert_eq!(asm.missing(), vec![0, 2]);
        assert!(!asm.is_complete());
        assert_eq!(reassemble(&[]), Err(ChunkError::Empty));
    }

    #[test]
    fn duplicates() {
        let (sm, cs) = chunks(97);
        let mut batch = cs.clone();
        batch.push(cs[1].clone());
        assert_eq!(reassemble(&batch), Err(ChunkError::Duplicate { index: 1 }));

        let mut asm = Assembler::new(&cs[0]).unwrap();
        assert_eq!(asm.insert(cs[1].clone()), Ok(Insert::Stored));
        assert_eq!(asm.insert(cs[1].clone()), Ok(Insert::Duplicate));
        let mut conflicting = cs[1].clone();
        conflicting.cells[0] ^= 0x55;
        assert_eq!(
            asm.insert(conflicting),
            Err(ChunkError::ConflictingDuplicate { index: 1 })
        );
        let mut last = Insert::Stored;
        for c in &cs {
            if c.chunk_index != 1 {
                last = asm.insert(c.clone()).unwrap();
            }
        }
        assert_eq!(last, Insert::Complete);
        assert_eq!(asm.finish().unwrap(), sm);
    }

    #[test]
    fn corrupt_chunks_fail_the_hash_or_inflate() {
        let (_, cs) = chunks(97);
        for (i, bit) in [(0usize, 0u8), (1, 3), (3, 7)] {
            let mut bad = cs.clone();
            bad[i].cells[5] ^= 1 << bit;
            let err = reassemble(&bad).unwrap_err();
            assert!(
                matches!(err, ChunkError::HashMismatch | ChunkError::Decompress(_)),
                "{err:?}"
            );
        }
        // A chunk shortened by a byte: the total no longer matches compressed_len.
        let mut short = cs.clone();
        short[2].cells.pop();
        assert!(reassemble(&short).is_err());
    }

    #[test]
    fn chunks_of_another_submap_are_inconsistent() {
        let (_, cs) = chunks(97);
        let mut other = cs.clone();
        other[1].submap.seq += 1;
        assert_eq!(
            reassemble(&other),
            Err(ChunkError::Inconsistent {
                index: 1,
                field: "submap"
            })
        );
        let mut other = cs.clone();
        other[2].geometry.resolution_m = 0.1;
        assert!(matches!(
            reassemble(&other),
            Err(ChunkError::Inconsistent {
                field: "geometry",
                ..
            })
        ));
        let mut other = cs.clone();
        other[2].content_hash[0] ^= 1;
        assert!(matches!(
            reassemble(&other),
            Err(ChunkError::Inconsistent {
                field: "content_hash",
                ..
            })
        ));
        let mut out = cs.clone();
        out[1].chunk_index = out[1].chunk_count;
        assert!(matches!(
            reassemble(&out),
            Err(ChunkError::IndexOutOfRange { .. })
        ));
    }

    #[test]
    fn finish_with_chunks_gives_back_what_arrived() {
        let sm = samples::submap_10k();
        let cs = split(&sm, 97).unwrap();
        let mut asm = Assembler::new(&cs[0]).unwrap();
        for c in cs.iter().rev() {
            asm.insert(c.clone()).unwrap();
        }
        let (back, chunks) = asm.clone().finish_with_chunks().unwrap();
        assert_eq!(back, sm);
        assert_eq!(chunks, cs);
        // Incomplete: an error, like finish.
        let mut partial = Assembler::new(&cs[0]).unwrap();
        partial.insert(cs[0].clone()).unwrap();
        assert!(matches!(
            partial.finish_with_chunks(),
            Err(ChunkError::Missing { .. })
        ));
    }

    #[test]
    fn hash_covers_cells_and_geometry() {
        let sm = samples::submap_10k();
        let h = sm.content_hash();
        let mut cells = sm.log_odds().to_vec();
        cells[5000] = cells[5000].wrapping_add(1);
        let other = Submap::new(sm.id, sm.geometry(), cells).unwrap();
        assert_ne!(other.content_hash(), h);
        let mut g = sm.geometry();
        g.anchor_theta_rad += 1e-6;
        let other = Submap::new(sm.id, g, sm.log_odds().to_vec()).unwrap();
        assert_ne!(other.content_hash(), h);
        assert_eq!(samples::submap_10k().content_hash(), h);
    }

    #[test]
    fn hit_offsets_travel_with_the_cells_and_are_hashed() {
        let sm = samples::submap_10k();
        let occupied = sm.log_odds().iter().filter(|&&q| q > 0).count();
        assert!(occupied > 0);
        let offsets: Vec<[i8; 2]> = (0..occupied)
            .map(|k| match k % 5 {
                0 => [-128, -128],
                _ => [(k % 255) as i8, -((k % 127) as i8)],
            })
            .collect();
        let with = Submap::with_hit_offsets(sm.id, sm.geometry(), sm.log_odds().to_vec(), offsets)
            .unwrap();
        // Without offsets the hash is the cells' alone (as before offsets existed).
        assert_ne!(with.content_hash(), sm.content_hash());
        for n in [97, DEFAULT_CHUNK_BYTES] {
            let back = reassemble(&split(&with, n).unwrap()).unwrap();
            assert_eq!(back, with);
            assert_eq!(back.hit_offsets(), with.hit_offsets());
        }
        // Offsets count the occupied cells, or are absent.
        for wrong in [1, occupied - 1, occupied + 1] {
            assert!(matches!(
                Submap::with_hit_offsets(
                    sm.id,
                    sm.geometry(),
                    sm.log_odds().to_vec(),
                    vec![[0, 0]; wrong]
                ),
                Err(ChunkError::InvalidSubmap(_))
            ));
        }
        // A stream whose tail is not whole offsets, or the wrong number of them, is refused.
        let mut raw = with.raw();
        raw.pop();
        let bad = Submap { ..with.clone() };
        let mut chunks = split(&bad, DEFAULT_CHUNK_BYTES).unwrap();
        let stream = miniz_oxide::deflate::compress_to_vec(&raw, DEFLATE_LEVEL);
        for c in &mut chunks {
            c.compressed_len = stream.len() as u32;
            c.cells = stream.clone();
        }
        assert!(matches!(
            reassemble(&chunks),
            Err(ChunkError::Decompress(_))
        ));
    }

    #[test]
    fn bad_inputs() {
        let sm = samples::submap_10k();
        assert!(matches!(split(&sm, 0), Err(ChunkError::Split(_))));
        assert!(matches!(
            split(&sm, MAX_CHUNK_CELL_BYTES + 1),
            Err(ChunkError::Split(_))
        ));
        assert!(matches!(
            Submap::new(sm.id, sm.geometry(), vec![0; 9]),
            Err(ChunkError::InvalidSubmap(_))
        ));
        let mut g = sm.geometry();
        g.resolution_m = f32::NAN;
        assert!(Submap::new(sm.id, g, sm.log_odds().to_vec()).is_err());
    }

    #[test]
    fn log_odds_quantisation() {
        assert_eq!(quantise_log_odds(0.0), 0);
        assert_eq!(quantise_log_odds(100.0), 127);
        assert_eq!(quantise_log_odds(-100.0), -128);
        assert_eq!(quantise_log_odds(f32::NAN), 0);
        for q in [-128i8, -3, 0, 1, 127] {
            assert_eq!(quantise_log_odds(dequantise_log_odds(q)), q);
        }
    }
}
