//! Occupancy grid in log-odds, stored as copy-on-write tiles.
//!
//! The grid is a sparse set of 32 × 32-cell tiles held as `Arc<Tile>`. Cloning a grid clones
//! only the tile pointers; a write goes through `Arc::make_mut`, so a particle's copy of a
//! sub-map allocates only the tiles its own scans changed. Growth is bounded: cells outside
//! a square of `max_extent_cells` around the grid origin are never allocated; updates there
//! are dropped and counted (`clipped_updates`).
//!
//! Cell `(i, j)` covers `[i·r, (i+1)·r) × [j·r, (j+1)·r)` of the grid's own frame (metres),
//! with `r` the resolution; its centre is `((i+½)·r, (j+½)·r)`.
//!
//! A finished grid can be frozen ([`OccupancyGrid::freeze`], module `frozen`): a compact
//! read-only form, a quarter of the bytes or less, that reads back bit for bit the same.

mod frozen;
mod insert;
mod ray;

pub use insert::InsertionModel;
pub use ray::for_each_ray_cell;

use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// log2 of the tile side in cells.
pub const TILE_BITS: u32 = 5;
/// Tile side in cells.
pub const TILE_SIDE: i32 = 1 << TILE_BITS;
const TILE_MASK: i32 = TILE_SIDE - 1;
const TILE_CELLS: usize = (TILE_SIDE * TILE_SIDE) as usize;
/// Default bound of a grid's side: 8192 cells (410 m at 5 cm).
pub const DEFAULT_MAX_EXTENT_CELLS: u32 = 8192;

/// Integer index of a grid cell.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize,
)]
pub struct CellIndex {
    pub x: i32,
    pub y: i32,
}

impl CellIndex {
    #[must_use]
    pub const fn new(x: i32, y: i32) -> Self {
        Self { x, y }
    }
}

/// Inclusive rectangle of cells. Empty when `min.x > max.x` or `min.y > max.y`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellBounds {
    pub min: CellIndex,
    pub max: CellIndex,
}

impl CellBounds {
    /// The empty rectangle.
    pub const EMPTY: Self = Self {
        min: CellIndex::new(0, 0),
        max: CellIndex::new(-1, -1),
    };

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y
    }

    /// The cells covered by whole tiles at `(tile_x, tile_y)` (empty for none).
    pub(crate) fn of_tiles(tiles: impl IntoIterator<Item = (i32, i32)>) -> Self {
        let mut out = Self {
            min: CellIndex::new(i32::MAX, i32::MAX),
            max: CellIndex::new(i32::MIN, i32::MIN),
        };
        let mut any = false;
        for (tx, ty) in tiles {
            any = true;
            let (cx, cy) = (tx * TILE_SIDE, ty * TILE_SIDE);
            out.min.x = out.min.x.min(cx);
            out.min.y = out.min.y.min(cy);
            out.max.x = out.max.x.max(cx + TILE_SIDE - 1);
            out.max.y = out.max.y.max(cy + TILE_SIDE - 1);
        }
        if any { out } else { Self::EMPTY }
    }

    /// Width in cells (0 when empty).
    #[must_use]
    pub fn width(&self) -> u32 {
        if self.is_empty() {
            0
        } else {
            (self.max.x - self.min.x + 1).unsigned_abs()
        }
    }

    /// Height in cells (0 when empty).
    #[must_use]
    pub fn height(&self) -> u32 {
        if self.is_empty() {
            0
        } else {
            (self.max.y - self.min.y + 1).unsigned_abs()
        }
    }

    #[must_use]
    pub fn contains(&self, cell: CellIndex) -> bool {
        cell.x >= self.min.x && cell.x <= self.max.x && cell.y >= self.min.y && cell.y <= self.max.y
    }

    /// The smallest rectangle containing both.
    #[must_use]
    pub fn union(&self, other: &Self) -> Self {
        if self.is_empty() {
            return *other;
        }
        if other.is_empty() {
            return *self;
        }
        Self {
            min: CellIndex::new(self.min.x.min(other.min.x), self.min.y.min(other.min.y)),
            max: CellIndex::new(self.max.x.max(other.max.x), self.max.y.max(other.max.y)),
        }
    }
}

/// One square block of cells: log-odds (0.0 = unknown) and, per cell, the running mean of
/// the scan endpoints that fell into it (offset from the cell centre, metres, and a weight).
/// The mean keeps the sub-cell position of walls, which the occupancy value alone loses: it
/// is what makes GMapping's matcher accurate at 5 cm cells, and our refinement uses it too.
///
/// The endpoint means are allocated with the tile's first endpoint: most tiles of a
/// sub-map see only free space (rays crossing them), and grids rebuilt from the wire form
/// have no endpoints at all, so they cost a quarter of the bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    log_odds: [f32; TILE_CELLS],
    hit_mean: Option<Box<[[f32; 3]; TILE_CELLS]>>,
}

impl Default for Tile {
    fn default() -> Self {
        Self {
            log_odds: [0.0; TILE_CELLS],
            hit_mean: None,
        }
    }
}

impl Tile {
    /// Heap bytes of the tile (its endpoint means included when allocated).
    #[must_use]
    pub fn heap_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self
                .hit_mean
                .as_ref()
                .map_or(0, |_| std::mem::size_of::<[[f32; 3]; TILE_CELLS]>())
    }
}

/// Weight at which a cell's endpoint mean starts forgetting old endpoints (exponential
/// averaging beyond it), so walls that moved are followed and f32 sums stay exact enough.
const HIT_MEAN_MAX_WEIGHT: f32 = 64.0;

/// A tiled log-odds occupancy grid with copy-on-write tiles (see the module docs).
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    resolution_m: f64,
    /// Tile coordinates of `tiles[0]`.
    origin_tile_x: i32,
    origin_tile_y: i32,
    width_tiles: i32,
    height_tiles: i32,
    /// Row-major, `width_tiles × height_tiles`.
    tiles: Vec<Option<Arc<Tile>>>,
    /// Allowed cells: `[-max_extent/2, max_extent/2)` on both axes.
    half_extent_cells: i32,
    clipped_updates: u64,
    /// The compact form of a frozen grid; `tiles` is then empty (see `frozen`).
    frozen: Option<Arc<frozen::Frozen>>,
}

impl OccupancyGrid {
    /// An empty grid with the default growth bound ([`DEFAULT_MAX_EXTENT_CELLS`]).
    #[must_use]
    pub fn new(resolution_m: f64) -> Self {
        Self::with_max_extent(resolution_m, DEFAULT_MAX_EXTENT_CELLS)
    }

    /// An empty grid whose side never exceeds `max_extent_cells` cells (rounded up to whole
    /// tiles), centred on the grid origin.
    #[must_use]
    pub fn with_max_extent(resolution_m: f64, max_extent_cells: u32) -> Self {
        let tiles_side = max_extent_cells.div_ceil(TILE_SIDE.unsigned_abs()).max(2);
        let tiles_side = tiles_side + tiles_side % 2;
        let half = i32::try_from(tiles_side / 2).unwrap_or(i32::MAX / (2 * TILE_SIDE)) * TILE_SIDE;
        Self {
            resolution_m,
            origin_tile_x: 0,
            origin_tile_y: 0,
            width_tiles: 0,
            height_tiles: 0,
            tiles: Vec::new(),
            half_extent_cells: half,
            clipped_updates: 0,
            frozen: None,
        }
    }

    #[must_use]
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Min/max cell indices covered by allocated tiles (empty when nothing was written).
    #[must_use]
    pub fn bounds(&self) -> CellBounds {
        if let Some(f) = &self.frozen {
            return f.bounds();
        }
        CellBounds::of_tiles((0..self.height_tiles).flat_map(|ty| {
            (0..self.width_tiles).filter_map(move |tx| {
                self.tiles[(ty * self.width_tiles + tx) as usize]
                    .is_some()
                    .then_some((self.origin_tile_x + tx, self.origin_tile_y + ty))
            })
        }))
    }

    /// Heap bytes of the allocated tiles and the tile-pointer array (a tile shared with
    /// another grid is counted in both).
    #[must_use]
    pub fn heap_bytes(&self) -> usize {
        if let Some(f) = &self.frozen {
            return f.tiles_bytes() + self.tiles_array_bytes();
        }
        self.tiles
            .iter()
            .flatten()
            .map(|t| t.heap_bytes())
            .sum::<usize>()
            + self.tiles_array_bytes()
    }

    /// Heap bytes of the tile-pointer array alone (of a frozen grid: its slot array,
    /// palette and tile list).
    #[must_use]
    pub fn tiles_array_bytes(&self) -> usize {
        self.tiles.capacity() * std::mem::size_of::<Option<Arc<Tile>>>()
            + self.frozen.as_ref().map_or(0, |f| f.array_bytes())
    }

    /// Calls `f` with the address of every allocated tile and its heap bytes (to count
    /// tiles shared between grids once).
    pub fn for_each_tile(&self, mut f: impl FnMut(usize, usize)) {
        if let Some(fr) = &self.frozen {
            fr.for_each_tile(f);
            return;
        }
        for t in self.tiles.iter().flatten() {
            f(Arc::as_ptr(t) as usize, t.heap_bytes());
        }
    }

    /// The rectangle of cells this grid may ever hold (its growth bound).
    #[must_use]
    pub fn limits(&self) -> CellBounds {
        let h = self.half_extent_cells;
        CellBounds {
            min: CellIndex::new(-h, -h),
            max: CellIndex::new(h - 1, h - 1),
        }
    }

    /// Log-odds of occupancy; 0.0 for unknown cells.
    #[must_use]
    #[inline]
    pub fn log_odds(&self, cell: CellIndex) -> f32 {
        if let Some(f) = &self.frozen {
            return f.log_odds_outlined(cell);
        }
        match self.tile(cell) {
            Some(tile) => tile.log_odds[cell_offset(cell)],
            None => 0.0,
        }
    }

    /// Probability of occupancy; 0.5 for unknown cells.
    #[must_use]
    pub fn probability(&self, cell: CellIndex) -> f32 {
        let l = self.log_odds(cell);
        1.0 / (1.0 + (-l).exp())
    }

    /// True once any scan has updated the cell.
    #[must_use]
    pub fn is_known(&self, cell: CellIndex) -> bool {
        self.log_odds(cell) != 0.0
    }

    /// The cell containing the point, in the grid's own frame.
    #[must_use]
    #[inline]
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> CellIndex {
        CellIndex::new(
            to_cell(x_m / self.resolution_m),
            to_cell(y_m / self.resolution_m),
        )
    }

    /// Centre of the cell, in metres, in the grid's own frame.
    #[must_use]
    pub fn cell_center_m(&self, cell: CellIndex) -> (f64, f64) {
        (
            (f64::from(cell.x) + 0.5) * self.resolution_m,
            (f64::from(cell.y) + 0.5) * self.resolution_m,
        )
    }

    /// Number of allocated tiles.
    #[must_use]
    pub fn num_tiles(&self) -> usize {
        if let Some(f) = &self.frozen {
            return f.num_tiles();
        }
        self.tiles.iter().filter(|t| t.is_some()).count()
    }

    /// Number of allocated tiles that are the same allocation in `other` (shared, not
    /// copied).
    #[must_use]
    pub fn num_tiles_shared_with(&self, other: &Self) -> usize {
        let mut shared = 0;
        for ty in 0..self.height_tiles {
            for tx in 0..self.width_tiles {
                let Some(mine) = &self.tiles[(ty * self.width_tiles + tx) as usize] else {
                    continue;
                };
                let (gx, gy) = (self.origin_tile_x + tx, self.origin_tile_y + ty);
                if let Some(theirs) = other.tile_at(gx, gy)
                    && Arc::ptr_eq(mine, theirs)
                {
                    shared += 1;
                }
            }
        }
        shared
    }

    /// Identities of the allocated tiles (addresses of their shared allocations): equal ids
    /// in two grids mean one tile in memory. For memory accounting and tests.
    #[must_use]
    pub fn tile_ids(&self) -> Vec<usize> {
        if let Some(f) = &self.frozen {
            return f.tile_ids();
        }
        self.tiles
            .iter()
            .flatten()
            .map(|t| Arc::as_ptr(t) as usize)
            .collect()
    }

    /// Updates dropped because they fell outside the growth bound.
    #[must_use]
    pub fn clipped_updates(&self) -> u64 {
        self.clipped_updates
    }

    /// Adds `delta` to a cell's log-odds and clamps to `[min, max]`. Returns false (and
    /// counts the update as clipped) when the cell is outside the growth bound.
    pub fn update_log_odds(&mut self, cell: CellIndex, delta: f32, min: f32, max: f32) -> bool {
        if self.frozen.is_some() {
            self.thaw();
        }
        let Some(tile) = self.tile_mut(cell) else {
            self.clipped_updates += 1;
            return false;
        };
        let v = &mut tile.log_odds[cell_offset(cell)];
        // A cell that reaches exactly 0.0 would read as unknown; nudge it.
        let nv = (*v + delta).clamp(min, max);
        *v = if nv == 0.0 {
            f32::EPSILON.copysign(delta)
        } else {
            nv
        };
        true
    }

    /// Adds a scan endpoint at `(x_m, y_m)` (grid frame) to its cell's endpoint mean.
    pub fn add_hit_point(&mut self, x_m: f64, y_m: f64) {
        let cell = self.cell_of(x_m, y_m);
        let (cx, cy) = self.cell_center_m(cell);
        let Some(m) = self.hit_mean_mut(cell) else {
            return;
        };
        if m[2] >= HIT_MEAN_MAX_WEIGHT {
            let k = (HIT_MEAN_MAX_WEIGHT - 1.0) / m[2];
            m[0] *= k;
            m[1] *= k;
            m[2] *= k;
        }
        m[0] += (x_m - cx) as f32;
        m[1] += (y_m - cy) as f32;
        m[2] += 1.0;
    }

    /// Sets a cell's endpoint mean to one endpoint at `(dx_m, dy_m)` from the cell centre
    /// (a finished sub-map rebuilt from its shared form, `submap::FinishedCells`).
    pub fn set_hit_offset(&mut self, cell: CellIndex, dx_m: f32, dy_m: f32) {
        if let Some(m) = self.hit_mean_mut(cell) {
            *m = [dx_m, dy_m, 1.0];
        }
    }

    /// The endpoint-mean slot (sum x, sum y, weight) of `cell`, thawed and allocated; None
    /// outside the grid's allowed extent.
    fn hit_mean_mut(&mut self, cell: CellIndex) -> Option<&mut [f32; 3]> {
        self.thaw();
        let tile = self.tile_mut(cell)?;
        let means = tile
            .hit_mean
            .get_or_insert_with(|| Box::new([[0.0; 3]; TILE_CELLS]));
        Some(&mut means[cell_offset(cell)])
    }

    /// Mean position (grid frame, metres) of the endpoints that fell into an occupied cell
    /// (log-odds > 0); None for free, unknown or never-hit cells.
    #[must_use]
    #[inline]
    pub fn hit_mean_m(&self, cell: CellIndex) -> Option<(f64, f64)> {
        let (m, l) = match &self.frozen {
            Some(f) => f.hit_sums(cell)?,
            None => {
                let tile = self.tile(cell)?;
                let i = cell_offset(cell);
                (tile.hit_mean.as_ref()?[i], tile.log_odds[i])
            }
        };
        if l <= 0.0 || m[2] <= 0.0 {
            return None;
        }
        let (cx, cy) = self.cell_center_m(cell);
        Some((cx + f64::from(m[0] / m[2]), cy + f64::from(m[1] / m[2])))
    }

    /// Visits every allocated cell that is known, with its log-odds.
    pub fn for_each_known(&self, mut f: impl FnMut(CellIndex, f32)) {
        if let Some(fr) = &self.frozen {
            fr.for_each_known(f);
            return;
        }
        for ty in 0..self.height_tiles {
            for tx in 0..self.width_tiles {
                let Some(tile) = &self.tiles[(ty * self.width_tiles + tx) as usize] else {
                    continue;
                };
                let bx = (self.origin_tile_x + tx) * TILE_SIDE;
                let by = (self.origin_tile_y + ty) * TILE_SIDE;
                for (i, &l) in tile.log_odds.iter().enumerate() {
                    if l != 0.0 {
                        let i = i as i32;
                        f(
                            CellIndex::new(bx + (i & TILE_MASK), by + (i >> TILE_BITS)),
                            l,
                        );
                    }
                }
            }
        }
    }

    #[inline]
    fn tile(&self, cell: CellIndex) -> Option<&Tile> {
        self.tile_at(cell.x >> TILE_BITS, cell.y >> TILE_BITS)
            .map(|t| &**t)
    }

    #[inline]
    fn tile_at(&self, tile_x: i32, tile_y: i32) -> Option<&Arc<Tile>> {
        let tx = tile_x - self.origin_tile_x;
        let ty = tile_y - self.origin_tile_y;
        if tx < 0 || ty < 0 || tx >= self.width_tiles || ty >= self.height_tiles {
            return None;
        }
        self.tiles[(ty * self.width_tiles + tx) as usize].as_ref()
    }

    /// The tile holding `cell`, allocated (or un-shared) for writing; None beyond the bound.
    /// The grid must be live (callers thaw it).
    fn tile_mut(&mut self, cell: CellIndex) -> Option<&mut Tile> {
        let h = self.half_extent_cells;
        if cell.x < -h || cell.y < -h || cell.x >= h || cell.y >= h {
            return None;
        }
        let (gx, gy) = (cell.x >> TILE_BITS, cell.y >> TILE_BITS);
        self.ensure_tiles(gx, gy, gx, gy);
        let tx = gx - self.origin_tile_x;
        let ty = gy - self.origin_tile_y;
        let slot = &mut self.tiles[(ty * self.width_tiles + tx) as usize];
        Some(Arc::make_mut(
            slot.get_or_insert_with(|| Arc::new(Tile::default())),
        ))
    }

    /// Grows the tile array (not the tiles) to cover the tile rectangle, clipped to the
    /// growth bound, with some slack so repeated growth is amortised.
    pub(crate) fn ensure_cells(&mut self, bounds: &CellBounds) {
        if bounds.is_empty() {
            return;
        }
        self.thaw();
        let h = self.half_extent_cells;
        let min_x = bounds.min.x.clamp(-h, h - 1) >> TILE_BITS;
        let min_y = bounds.min.y.clamp(-h, h - 1) >> TILE_BITS;
        let max_x = bounds.max.x.clamp(-h, h - 1) >> TILE_BITS;
        let max_y = bounds.max.y.clamp(-h, h - 1) >> TILE_BITS;
        self.ensure_tiles(min_x, min_y, max_x, max_y);
    }

    fn ensure_tiles(&mut self, min_x: i32, min_y: i32, max_x: i32, max_y: i32) {
        let inside = self.width_tiles > 0
            && min_x >= self.origin_tile_x
            && min_y >= self.origin_tile_y
            && max_x < self.origin_tile_x + self.width_tiles
            && max_y < self.origin_tile_y + self.height_tiles;
        if inside {
            return;
        }
        const SLACK: i32 = 2;
        let limit = self.half_extent_cells >> TILE_BITS;
        let (mut nx0, mut ny0, mut nx1, mut ny1) =
            (min_x - SLACK, min_y - SLACK, max_x + SLACK, max_y + SLACK);
        if self.width_tiles > 0 {
            nx0 = nx0.min(self.origin_tile_x);
            ny0 = ny0.min(self.origin_tile_y);
            nx1 = nx1.max(self.origin_tile_x + self.width_tiles - 1);
            ny1 = ny1.max(self.origin_tile_y + self.height_tiles - 1);
        }
        nx0 = nx0.max(-limit);
        ny0 = ny0.max(-limit);
        nx1 = nx1.min(limit - 1);
        ny1 = ny1.min(limit - 1);
        let (nw, nh) = (nx1 - nx0 + 1, ny1 - ny0 + 1);
        let mut tiles: Vec<Option<Arc<Tile>>> = vec![None; (nw * nh) as usize];
        for ty in 0..self.height_tiles {
            for tx in 0..self.width_tiles {
                let old = &mut self.tiles[(ty * self.width_tiles + tx) as usize];
                if old.is_some() {
                    let ox = self.origin_tile_x + tx - nx0;
                    let oy = self.origin_tile_y + ty - ny0;
                    tiles[(oy * nw + ox) as usize] = old.take();
                }
            }
        }
        self.tiles = tiles;
        self.origin_tile_x = nx0;
        self.origin_tile_y = ny0;
        self.width_tiles = nw;
        self.height_tiles = nh;
    }
}

#[inline]
fn cell_offset(cell: CellIndex) -> usize {
    (((cell.y & TILE_MASK) << TILE_BITS) | (cell.x & TILE_MASK)) as usize
}

/// Floor of a cell coordinate, saturating far outside the i32 range (and NaN -> i32::MIN,
/// which is outside every grid's bound).
#[inline]
pub(crate) fn to_cell(v: f64) -> i32 {
    if v.is_nan() {
        return i32::MIN;
    }
    v.floor().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoint_means_are_allocated_only_in_tiles_with_hits() {
        let mut g = OccupancyGrid::new(0.05);
        // Free space only (as rays crossing a tile, or a grid rebuilt from the wire form).
        g.update_log_odds(CellIndex::new(1, 1), -0.2, -2.0, 2.0);
        let free_tile = std::mem::size_of::<Tile>();
        assert_eq!(g.heap_bytes() - g.tiles_array_bytes(), free_tile);
        assert_eq!(g.hit_mean_m(CellIndex::new(1, 1)), None);
        // An endpoint in another tile allocates that tile's means only.
        g.update_log_odds(CellIndex::new(100, 1), 0.5, -2.0, 2.0);
        g.add_hit_point(100.5 * 0.05 + 0.01, 1.5 * 0.05);
        assert_eq!(
            g.heap_bytes() - g.tiles_array_bytes(),
            2 * free_tile + std::mem::size_of::<[[f32; 3]; TILE_CELLS]>()
        );
        let (x, _) = g.hit_mean_m(CellIndex::new(100, 1)).unwrap_or_default();
        assert!((x - (100.5 * 0.05 + 0.01)).abs() < 1e-6, "{x}");
    }

    #[test]
    fn unknown_cells_read_as_unknown() {
        let g = OccupancyGrid::new(0.05);
        assert_eq!(g.log_odds(CellIndex::new(3, -7)), 0.0);
        assert!((g.probability(CellIndex::new(3, -7)) - 0.5).abs() < 1e-6);
        assert!(g.bounds().is_empty());
        assert_eq!(g.num_tiles(), 0);
    }

    #[test]
    fn cell_of_and_center_round_trip() {
        let g = OccupancyGrid::new(0.05);
        for &(x, y) in &[(0.0, 0.0), (-0.01, 0.02), (1.234, -5.678), (-100.0, 100.0)] {
            let c = g.cell_of(x, y);
            let (cx, cy) = g.cell_center_m(c);
            assert!((cx - x).abs() <= 0.025 + 1e-9 && (cy - y).abs() <= 0.025 + 1e-9);
            assert_eq!(g.cell_of(cx, cy), c);
        }
        assert_eq!(g.cell_of(-0.01, 0.01), CellIndex::new(-1, 0));
    }

    #[test]
    fn updates_clamp_and_grow_bounds() {
        let mut g = OccupancyGrid::new(0.1);
        let c = CellIndex::new(-40, 70);
        for _ in 0..20 {
            assert!(g.update_log_odds(c, 0.9, -2.0, 3.5));
        }
        assert_eq!(g.log_odds(c), 3.5);
        assert!(g.bounds().contains(c));
        assert_eq!(g.num_tiles(), 1);
        g.update_log_odds(CellIndex::new(500, 500), -0.4, -2.0, 3.5);
        assert_eq!(g.num_tiles(), 2);
        assert_eq!(g.log_odds(c), 3.5, "growth must keep old tiles");
        assert!(g.bounds().contains(CellIndex::new(500, 500)));
    }

    #[test]
    fn growth_is_bounded() {
        let mut g = OccupancyGrid::with_max_extent(0.05, 128);
        assert!(g.update_log_odds(CellIndex::new(63, -64), 1.0, -2.0, 2.0));
        assert!(!g.update_log_odds(CellIndex::new(64, 0), 1.0, -2.0, 2.0));
        assert!(!g.update_log_odds(CellIndex::new(0, -100_000), 1.0, -2.0, 2.0));
        assert_eq!(g.clipped_updates(), 2);
        assert!(g.limits().contains(CellIndex::new(-64, 63)));
        assert!(!g.limits().contains(CellIndex::new(64, 0)));
    }

    #[test]
    fn clones_share_tiles_until_written() {
        let mut a = OccupancyGrid::new(0.05);
        for i in 0..200 {
            a.update_log_odds(CellIndex::new(i, i / 2), 1.0, -2.0, 2.0);
        }
        let tiles = a.num_tiles();
        let mut b = a.clone();
        assert_eq!(b.num_tiles_shared_with(&a), tiles);
        b.update_log_odds(CellIndex::new(5, 2), -0.5, -2.0, 2.0);
        assert_eq!(b.num_tiles_shared_with(&a), tiles - 1);
        assert_eq!(a.log_odds(CellIndex::new(5, 2)), 1.0);
    }
}
