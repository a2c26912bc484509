//! One chunk of a finished sub-map's compressed log-odds grid.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::ids::RobotId;
use crate::validate::{finite, in_range};

/// Largest grid a sub-map may have, in cells (2048 x 2048).
pub const MAX_SUBMAP_CELLS: u64 = 1 << 22;
/// Most compressed cell bytes one chunk may carry (leaves room for the header fields
/// inside [`crate::MAX_MESSAGE_BYTES`]).
pub const MAX_CHUNK_CELL_BYTES: usize = crate::MAX_MESSAGE_BYTES - 1024;

/// A sub-map is named by the robot that built it and that robot's sub-map counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct SubmapId {
    pub robot: RobotId,
    pub seq: u32,
}

/// The geometry of a sub-map: shared by all its chunks.
///
/// The grid is row-major, row 0 first; cell `(col, row)` covers
/// `[origin + col*res, origin + (col+1)*res) x [origin + row*res, ...)` in the anchor frame,
/// and the anchor frame is `local_from_anchor = (anchor_x_m, anchor_y_m, anchor_theta_rad)`
/// in the building robot's local map frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SubmapGeometry {
    pub anchor_x_m: f32,
    pub anchor_y_m: f32,
    pub anchor_theta_rad: f32,
    /// Corner of cell (0, 0) in the anchor frame.
    pub origin_x_m: f32,
    pub origin_y_m: f32,
    pub resolution_m: f32,
    pub width: u32,
    pub height: u32,
}

impl SubmapGeometry {
    pub fn cell_count(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height)
    }

    pub fn validate(&self) -> Result<(), WireError> {
        finite("anchor_x_m", self.anchor_x_m)?;
        finite("anchor_y_m", self.anchor_y_m)?;
        finite("anchor_theta_rad", self.anchor_theta_rad)?;
        finite("origin_x_m", self.origin_x_m)?;
        finite("origin_y_m", self.origin_y_m)?;
        in_range("resolution_m", self.resolution_m, 1e-3, 10.0)?;
        if self.width == 0 || self.height == 0 {
            return Err(WireError::invalid("width", "the grid is empty"));
        }
        if self.cell_count() > MAX_SUBMAP_CELLS {
            return Err(WireError::invalid(
                "width",
                format!(
                    "{}x{} cells, at most {MAX_SUBMAP_CELLS} allowed",
                    self.width, self.height
                ),
            ));
        }
        Ok(())
    }
}

/// Chunk `chunk_index` of `chunk_count` of a sub-map's compressed cells. Every chunk
/// carries the full description, so any one chunk says what is missing.
/// Made by [`crate::chunking::split`], put back together by [`crate::chunking::reassemble`]
/// or [`crate::chunking::Assembler`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubmapChunk {
    pub submap: SubmapId,
    pub geometry: SubmapGeometry,
    pub chunk_index: u16,
    pub chunk_count: u16,
    /// Length of the whole compressed cell stream (all chunks together).
    pub compressed_len: u32,
    /// SHA-256 of the whole sub-map (see [`crate::chunking::Submap::content_hash`]).
    pub content_hash: [u8; 32],
    /// This chunk's slice of the compressed cell stream.
    #[serde(with = "crate::bytes_serde")]
    pub cells: Vec<u8>,
}

impl Message for SubmapChunk {
    const KIND: MessageKind = MessageKind::SubmapChunk;

    fn validate(&self) -> Result<(), WireError> {
        self.geometry.validate()?;
        if self.chunk_count == 0 {
            return Err(WireError::invalid("chunk_count", "is zero"));
        }
        if self.chunk_index >= self.chunk_count {
            return Err(WireError::invalid(
                "chunk_index",
                format!("{} >= chunk_count {}", self.chunk_index, self.chunk_count),
            ));
        }
        if self.cells.is_empty() {
            return Err(WireError::invalid("cells", "empty chunk"));
        }
        if self.cells.len() > MAX_CHUNK_CELL_BYTES {
            return Err(WireError::invalid(
                "cells",
                format!("{} bytes, at most {MAX_CHUNK_CELL_BYTES}", self.cells.len()),
            ));
        }
        if self.cells.len() as u64 > u64::from(self.compressed_len) {
            return Err(WireError::invalid("cells", "longer than compressed_len"));
        }
        let max = crate::chunking::max_compressed_len(self.geometry.cell_count());
        if u64::from(self.compressed_len) > max {
            return Err(WireError::invalid(
                "compressed_len",
                format!(
                    "{} bytes is impossible for the grid (max {max})",
                    self.compressed_len
                ),
            ));
        }
        if u32::from(self.chunk_count) > self.compressed_len {
            return Err(WireError::invalid("chunk_count", "more chunks than bytes"));
        }
        Ok(())
    }
}
