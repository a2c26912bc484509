//! Simulated worlds: an occupancy grid of free space, walls and rubble (unknown outside the
//! site), the marks that go with it (home, docks, objects of interest, danger zones), ROS
//! map_server files, a procedural generator of collapsed buildings, and ray casting.
//!
//! Cells are indexed `(ix, iy)` with `iy = 0` the *bottom* row (smallest y), as in
//! map_server's origin convention; `origin` is the world position of cell (0, 0)'s lower-left
//! corner.

pub mod cmd;
mod files;
pub mod generate;
pub mod map_server;
pub mod marks;
pub mod raycast;
pub mod reach;
pub mod starts;
mod yaml;

pub use files::{Generated, Site, SiteError, load_site, save_site, sidecar_text, site_paths};
pub use marks::{DangerZone, Marks, ObjectKind, ObjectOfInterest};
pub use raycast::RayHit;
pub use reach::Reachability;
pub use starts::{Deployment, StartError, StartRule, deploy};

/// What one world cell holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cell {
    /// Open floor: robots drive here, rays pass.
    Free,
    /// Structural wall: blocks robots and rays; counted by [`World::walls_crossed`].
    Wall,
    /// Debris: blocks robots and rays (the laser sees it) but is not a structural wall, so
    /// the radio model does not count it as one.
    Rubble,
    /// Outside the known site (map_server's unknown): robots may not enter; rays pass
    /// through without a return.
    Unknown,
}

impl Cell {
    /// Whether a robot body may overlap this cell.
    #[must_use]
    pub fn is_traversable(self) -> bool {
        self == Cell::Free
    }

    /// Whether a laser / camera ray stops here.
    #[must_use]
    pub fn blocks_rays(self) -> bool {
        matches!(self, Cell::Wall | Cell::Rubble)
    }
}

/// A world: a grid of [`Cell`]s with a resolution and an origin, in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    resolution_m: f64,
    origin_x_m: f64,
    origin_y_m: f64,
    width: usize,
    height: usize,
    cells: Vec<Cell>,
}

/// A world could not be built from the given dimensions or cells.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error("resolution must be finite and > 0, got {0}")]
    Resolution(f64),
    #[error("origin must be finite, got ({0}, {1})")]
    Origin(f64, f64),
    #[error("a world needs at least one cell, got {width} x {height}")]
    Empty { width: usize, height: usize },
    #[error("{width} x {height} needs {expected} cells, got {got}")]
    CellCount {
        width: usize,
        height: usize,
        expected: usize,
        got: usize,
    },
}

impl World {
    /// A world of `width` x `height` cells, all `fill`.
    ///
    /// # Errors
    /// Non-positive or non-finite resolution, non-finite origin, or zero cells.
    pub fn new(
        resolution_m: f64,
        origin_x_m: f64,
        origin_y_m: f64,
        width: usize,
        height: usize,
        fill: Cell,
    ) -> Result<Self, WorldError> {
        Self::from_cells(
            resolution_m,
            origin_x_m,
            origin_y_m,
            width,
            height,
            vec![fill; width.saturating_mul(height)],
        )
    }

    /// A world from row-major cells (row 0 at the bottom).
    ///
    /// # Errors
    /// As [`World::new`], or when `cells.len() != width * height`.
    pub fn from_cells(
        resolution_m: f64,
        origin_x_m: f64,
        origin_y_m: f64,
        width: usize,
        height: usize,
        cells: Vec<Cell>,
    ) -> Result<Self, WorldError> {
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(WorldError::Resolution(resolution_m));
        }
        if !(origin_x_m.is_finite() && origin_y_m.is_finite()) {
            return Err(WorldError::Origin(origin_x_m, origin_y_m));
        }
        if width == 0 || height == 0 {
            return Err(WorldError::Empty { width, height });
        }
        let expected = width.saturating_mul(height);
        if cells.len() != expected {
            return Err(WorldError::CellCount {
                width,
                height,
                expected,
                got: cells.len(),
            });
        }
        Ok(Self {
            resolution_m,
            origin_x_m,
            origin_y_m,
            width,
            height,
            cells,
        })
    }

    #[must_use]
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }
    #[must_use]
    pub fn origin_m(&self) -> [f64; 2] {
        [self.origin_x_m, self.origin_y_m]
    }
    #[must_use]
    pub fn width(&self) -> usize {
        self.width
    }
    #[must_use]
    pub fn height(&self) -> usize {
        self.height
    }
    /// Size of the grid in metres (x, y).
    #[must_use]
    pub fn size_m(&self) -> [f64; 2] {
        [
            self.width as f64 * self.resolution_m,
            self.height as f64 * self.resolution_m,
        ]
    }
    /// All cells, row-major, row 0 at the bottom.
    #[must_use]
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// The cell at `(ix, iy)`; outside the grid is [`Cell::Unknown`].
    #[must_use]
    pub fn cell(&self, ix: i64, iy: i64) -> Cell {
        match self.index(ix, iy) {
            Some(i) => self.cells[i],
            None => Cell::Unknown,
        }
    }

    /// Sets the cell at `(ix, iy)`; outside the grid is ignored.
    pub fn set_cell(&mut self, ix: i64, iy: i64, cell: Cell) {
        if let Some(i) = self.index(ix, iy) {
            self.cells[i] = cell;
        }
    }

    /// Row-major index of `(ix, iy)`, `None` outside the grid.
    #[must_use]
    pub fn index(&self, ix: i64, iy: i64) -> Option<usize> {
        let x = usize::try_from(ix).ok()?;
        let y = usize::try_from(iy).ok()?;
        (x < self.width && y < self.height).then(|| y * self.width + x)
    }

    /// The cell containing the world point (may lie outside the grid).
    #[must_use]
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> (i64, i64) {
        (
            ((x_m - self.origin_x_m) / self.resolution_m).floor() as i64,
            ((y_m - self.origin_y_m) / self.resolution_m).floor() as i64,
        )
    }

    /// World position of the centre of cell `(ix, iy)`.
    #[must_use]
    pub fn cell_centre_m(&self, ix: i64, iy: i64) -> [f64; 2] {
        [
            self.origin_x_m + (ix as f64 + 0.5) * self.resolution_m,
            self.origin_y_m + (iy as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// The cell under a world point.
    #[must_use]
    pub fn cell_at_m(&self, x_m: f64, y_m: f64) -> Cell {
        let (ix, iy) = self.cell_of(x_m, y_m);
        self.cell(ix, iy)
    }

    /// Fills the axis-aligned rectangle of cells `[ix0, ix1) x [iy0, iy1)` (clipped).
    pub fn fill_cells(&mut self, ix0: i64, iy0: i64, ix1: i64, iy1: i64, cell: Cell) {
        let x0 = ix0.max(0);
        let y0 = iy0.max(0);
        let x1 = ix1.min(self.width as i64);
        let y1 = iy1.min(self.height as i64);
        for iy in y0..y1 {
            for ix in x0..x1 {
                self.set_cell(ix, iy, cell);
            }
        }
    }

    /// Whether a disc of `radius_m` centred at the point overlaps only traversable cells.
    #[must_use]
    pub fn disc_is_free(&self, x_m: f64, y_m: f64, radius_m: f64) -> bool {
        let (ix0, iy0) = self.cell_of(x_m - radius_m, y_m - radius_m);
        let (ix1, iy1) = self.cell_of(x_m + radius_m, y_m + radius_m);
        let r = self.resolution_m;
        for iy in iy0..=iy1 {
            for ix in ix0..=ix1 {
                if self.cell(ix, iy).is_traversable() {
                    continue;
                }
                // Closest point of the cell's square to the disc centre.
                let cx0 = self.origin_x_m + ix as f64 * r;
                let cy0 = self.origin_y_m + iy as f64 * r;
                let dx = x_m - x_m.clamp(cx0, cx0 + r);
                let dy = y_m - y_m.clamp(cy0, cy0 + r);
                if dx * dx + dy * dy < radius_m * radius_m {
                    return false;
                }
            }
        }
        true
    }

    /// Number of cells of each kind: `[free, wall, rubble, unknown]`.
    #[must_use]
    pub fn cell_counts(&self) -> [usize; 4] {
        let mut n = [0; 4];
        for c in &self.cells {
            n[match c {
                Cell::Free => 0,
                Cell::Wall => 1,
                Cell::Rubble => 2,
                Cell::Unknown => 3,
            }] += 1;
        }
        n
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn cell_lookup_and_bounds() {
        let mut w = World::new(0.5, -1.0, -2.0, 4, 3, Cell::Free).unwrap();
        w.set_cell(3, 2, Cell::Wall);
        assert_eq!(w.cell_of(-1.0, -2.0), (0, 0));
        assert_eq!(w.cell_of(0.9, -0.6), (3, 2));
        assert_eq!(w.cell_at_m(0.9, -0.6), Cell::Wall);
        assert_eq!(w.cell(4, 0), Cell::Unknown);
        assert_eq!(w.cell(-1, 0), Cell::Unknown);
        assert_eq!(w.cell_centre_m(0, 0), [-0.75, -1.75]);
        assert!(World::new(0.0, 0.0, 0.0, 1, 1, Cell::Free).is_err());
        assert!(World::new(0.1, 0.0, 0.0, 0, 1, Cell::Free).is_err());
    }

    #[test]
    fn disc_overlap_uses_the_cell_squares() {
        let mut w = World::new(1.0, 0.0, 0.0, 5, 5, Cell::Free).unwrap();
        w.set_cell(3, 2, Cell::Wall); // square [3,4] x [2,3]
        assert!(w.disc_is_free(2.5, 2.5, 0.49));
        assert!(!w.disc_is_free(2.5, 2.5, 0.51));
        // Diagonal corner at distance sqrt(0.5^2+0.5^2) = 0.707 from (2.5, 1.5).
        assert!(w.disc_is_free(2.5, 1.5, 0.70));
        assert!(!w.disc_is_free(2.5, 1.5, 0.72));
    }
}
