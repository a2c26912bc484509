//! The global map on the mesh: a summary of the current version (what every node must
//! agree on, and which tiles make it up) and the rendered map cut into fixed-size tiles,
//! so a receiver on a thin link fetches only the tiles whose content changed.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::ids::RobotId;
use crate::msg::status::MapVersion;
use crate::validate::{finite, in_range, max_len};

/// Side of a square tile, in cells.
pub const TILE_CELLS: u16 = 64;
/// Most tiles one global map may have (4096 tiles of 64 x 64 cells: 820 m x 820 m at
/// 0.2 m, 205 m x 205 m at 0.05 m).
pub const MAX_GLOBAL_TILES: usize = 4096;
/// Most robots placed in one summary.
pub const MAX_PLACED_ROBOTS: usize = 256;
/// Occupancy value of an unknown cell (cells are 0..=100 % occupied otherwise, as in ROS
/// `nav_msgs/OccupancyGrid`, whose -1 is 255 here).
pub const UNKNOWN_CELL: u8 = 255;
const TILE_HASH_DOMAIN: &[u8] = b"meshslam-tile-v1\0";
const DEFLATE_LEVEL: u8 = 6;

/// A tile's place and content hash in a summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TileRef {
    /// Tile column: the tile covers `[tx, tx + 1) * TILE_CELLS * resolution_m` in x of the
    /// global frame.
    pub tx: i32,
    pub ty: i32,
    /// First 8 bytes of [`tile_hash`] of its cells.
    pub hash: [u8; 8],
}

/// Where one robot's local map frame sits in the global frame (`global_from_local`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotPlacement {
    pub robot: RobotId,
    pub x_m: f32,
    pub y_m: f32,
    pub theta_rad: f32,
}

/// The master's current global map: version and digest, the tiles that make it up, and
/// where each merged robot's local frame sits. Published on `map/global` whenever the
/// version changes and periodically (late joiners).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GlobalMapSummary {
    pub version: MapVersion,
    /// The master that rendered this version.
    pub master: RobotId,
    pub resolution_m: f32,
    /// Sub-maps and accepted inter-robot constraints in this version.
    pub submap_count: u32,
    pub constraint_count: u32,
    pub tiles: Vec<TileRef>,
    pub robots: Vec<RobotPlacement>,
}

impl Message for GlobalMapSummary {
    const KIND: MessageKind = MessageKind::GlobalMapSummary;

    fn validate(&self) -> Result<(), WireError> {
        in_range("resolution_m", self.resolution_m, 1e-3, 10.0)?;
        max_len("tiles", self.tiles.len(), MAX_GLOBAL_TILES)?;
        max_len("robots", self.robots.len(), MAX_PLACED_ROBOTS)?;
        for r in &self.robots {
            finite("robots.x_m", r.x_m)?;
            finite("robots.y_m", r.y_m)?;
            finite("robots.theta_rad", r.theta_rad)?;
        }
        Ok(())
    }
}

/// One tile of the rendered global map: `TILE_CELLS`² occupancy cells (row-major, row 0
/// at the lowest y), DEFLATE-compressed. Published on `map/global/tile/<tx>/<ty>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GlobalMapTile {
    /// The map version this tile was rendered for (tiles that did not change keep the
    /// version that last changed them).
    pub version: u64,
    pub tx: i32,
    pub ty: i32,
    pub resolution_m: f32,
    pub hash: [u8; 8],
    #[serde(with = "crate::bytes_serde")]
    pub cells: Vec<u8>,
}

/// SHA-256 (domain-separated) of a tile's raw cells, cut to 8 bytes.
pub fn tile_hash(cells: &[u8]) -> [u8; 8] {
    let mut h = Sha256::new();
    h.update(TILE_HASH_DOMAIN);
    h.update(cells);
    let full = h.finalize();
    let mut out = [0u8; 8];
    out.copy_from_slice(&full[..8]);
    out
}

fn tile_len() -> usize {
    usize::from(TILE_CELLS) * usize::from(TILE_CELLS)
}

impl GlobalMapTile {
    /// Compresses `cells` (exactly `TILE_CELLS`² occupancy values) into a tile.
    pub fn new(
        version: u64,
        tx: i32,
        ty: i32,
        resolution_m: f32,
        cells: &[u8],
    ) -> Result<Self, WireError> {
        if cells.len() != tile_len() {
            return Err(WireError::invalid(
                "cells",
                format!("{} cells, a tile has {}", cells.len(), tile_len()),
            ));
        }
        Ok(Self {
            version,
            tx,
            ty,
            resolution_m,
            hash: tile_hash(cells),
            cells: miniz_oxide::deflate::compress_to_vec(cells, DEFLATE_LEVEL),
        })
    }

    /// The tile's raw cells, checked against its hash.
    pub fn decode_cells(&self) -> Result<Vec<u8>, WireError> {
        let cells = miniz_oxide::inflate::decompress_to_vec_with_limit(&self.cells, tile_len())
            .map_err(|e| WireError::invalid("cells", format!("bad DEFLATE stream: {e:?}")))?;
        if cells.len() != tile_len() {
            return Err(WireError::invalid(
                "cells",
                format!(
                    "{} cells after inflating, a tile has {}",
                    cells.len(),
                    tile_len()
                ),
            ));
        }
        if tile_hash(&cells) != self.hash {
            return Err(WireError::invalid("hash", "does not match the cells"));
        }
        if let Some(bad) = cells.iter().find(|&&c| c > 100 && c != UNKNOWN_CELL) {
            return Err(WireError::invalid(
                "cells",
                format!("occupancy {bad} is neither 0..=100 nor unknown (255)"),
            ));
        }
        Ok(cells)
    }
}

impl Message for GlobalMapTile {
    const KIND: MessageKind = MessageKind::GlobalMapTile;

    fn validate(&self) -> Result<(), WireError> {
        in_range("resolution_m", self.resolution_m, 1e-3, 10.0)?;
        if self.cells.is_empty() {
            return Err(WireError::invalid("cells", "empty"));
        }
        // A tile compresses to less than its raw size plus DEFLATE's stored-block overhead.
        max_len("cells", self.cells.len(), tile_len() + 64)
    }
}

/// Most inter-robot constraints one [`ConstraintList`] carries (about 30 bytes each: well
/// under [`crate::MAX_MESSAGE_BYTES`]).
pub const MAX_LISTED_CONSTRAINTS: usize = 1500;

/// Where an inter-robot constraint stands in the master's merge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum ConstraintStatus {
    /// In the global pose graph of this version.
    Accepted,
    /// The operator rejected it (a [`crate::ConstraintDecision`]); out until restored.
    RejectedByOperator,
    /// Outlier: not in the maximum pairwise-consistent set of its robot pair.
    RejectedByConsistency,
    /// Outlier: consistent, but the optimised graph disagreed with it.
    RejectedByGraph,
}

/// One inter-robot constraint. Its id is the pair `(a, b)`, `a < b`, of different robots
/// (the merge keeps at most one per pair), the same on every node.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ListedConstraint {
    pub a: crate::SubmapId,
    pub b: crate::SubmapId,
    /// Pose of sub-map `b` in sub-map `a`'s frame.
    pub x_m: f32,
    pub y_m: f32,
    pub theta_rad: f32,
    /// Match score, 0..=1.
    pub score: f32,
    pub status: ConstraintStatus,
}

/// The master's inter-robot constraints for `version`, on `map/constraints`: published
/// when the list changes and repeated with the summary. Strictly sorted by `(a, b)`; when
/// there are more than [`MAX_LISTED_CONSTRAINTS`], accepted and operator-rejected ones are
/// kept first and `total` says how many there are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstraintList {
    pub version: MapVersion,
    pub master: RobotId,
    pub total: u32,
    pub constraints: Vec<ListedConstraint>,
}

impl Message for ConstraintList {
    const KIND: MessageKind = MessageKind::ConstraintList;

    fn validate(&self) -> Result<(), WireError> {
        max_len(
            "constraints",
            self.constraints.len(),
            MAX_LISTED_CONSTRAINTS,
        )?;
        if (self.total as usize) < self.constraints.len() {
            return Err(WireError::invalid(
                "total",
                "fewer than the listed constraints",
            ));
        }
        for c in &self.constraints {
            if c.a >= c.b || c.a.robot == c.b.robot {
                return Err(WireError::invalid(
                    "constraints.a",
                    "must be a < b and of different robots",
                ));
            }
            finite("constraints.x_m", c.x_m)?;
            finite("constraints.y_m", c.y_m)?;
            finite("constraints.theta_rad", c.theta_rad)?;
            in_range("constraints.score", c.score, 0.0, 1.0)?;
        }
        if self
            .constraints
            .windows(2)
            .any(|w| (w[0].a, w[0].b) >= (w[1].a, w[1].b))
        {
            return Err(WireError::invalid(
                "constraints",
                "not strictly sorted by (a, b)",
            ));
        }
        Ok(())
    }
}
