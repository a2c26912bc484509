//! A dense three-state view of an occupancy grid (unknown / free / occupied), the input of
//! every exploration step. Classifying once per planning cycle makes the later passes plain
//! array scans instead of tile look-ups.

use super::{ExploreError, positive};
use crate::grid::{CellBounds, CellIndex, OccupancyGrid};
use serde::{Deserialize, Serialize};

/// What the map knows about a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[repr(u8)]
pub enum CellClass {
    #[default]
    Unknown = 0,
    Free = 1,
    Occupied = 2,
}

/// Log-odds thresholds that turn an [`OccupancyGrid`] into a [`NavGrid`]. Cells between the
/// two thresholds (seen, but not conclusively) stay unknown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassifyOptions {
    /// A cell is free when its log-odds is at most this (< 0). The default -0.35 (p ≈ 0.41)
    /// needs two misses with the default insertion model.
    pub free_max_log_odds: f32,
    /// A cell is occupied when its log-odds is at least this (> 0). The default 0.4
    /// (p ≈ 0.6) is one hit with the default insertion model.
    pub occupied_min_log_odds: f32,
}

impl Default for ClassifyOptions {
    fn default() -> Self {
        Self {
            free_max_log_odds: -0.35,
            occupied_min_log_odds: 0.4,
        }
    }
}

impl ClassifyOptions {
    pub fn validate(&self) -> Result<(), ExploreError> {
        let (f, o) = (self.free_max_log_odds, self.occupied_min_log_odds);
        if !(f.is_finite() && o.is_finite() && f < 0.0 && o > 0.0) {
            return Err(ExploreError::InvalidParameter {
                name: "free_max_log_odds/occupied_min_log_odds",
                reason: format!(
                    "need free_max_log_odds < 0 < occupied_min_log_odds, got {f} and {o}"
                ),
            });
        }
        Ok(())
    }

    /// The class of one log-odds value.
    #[must_use]
    pub fn classify(&self, log_odds: f32) -> CellClass {
        if log_odds >= self.occupied_min_log_odds {
            CellClass::Occupied
        } else if log_odds <= self.free_max_log_odds {
            CellClass::Free
        } else {
            CellClass::Unknown
        }
    }
}

/// A dense rectangle of classified cells. Cell `(i, j)` of the source grid is local cell
/// `(i - origin.x, j - origin.y)`; positions are metres in the source grid's frame. Cells
/// outside the rectangle read as unknown.
#[derive(Debug, Clone, PartialEq)]
pub struct NavGrid {
    resolution_m: f64,
    origin: CellIndex,
    width: usize,
    height: usize,
    cells: Vec<CellClass>,
}

impl NavGrid {
    /// An all-unknown grid of `width × height` cells whose local cell (0, 0) is `origin`.
    pub fn new(
        resolution_m: f64,
        origin: CellIndex,
        width: usize,
        height: usize,
    ) -> Result<Self, ExploreError> {
        positive("resolution_m", resolution_m)?;
        let n = width
            .checked_mul(height)
            .filter(|&n| n > 0 && n <= u32::MAX as usize);
        let Some(n) = n else {
            return Err(ExploreError::InvalidParameter {
                name: "width/height",
                reason: format!("need 0 < width × height < 2^32, got {width} × {height}"),
            });
        };
        // Keep every local cell addressable as an i32 cell index.
        if i32::try_from(width).is_err()
            || i32::try_from(height).is_err()
            || origin.x.checked_add(width as i32).is_none()
            || origin.y.checked_add(height as i32).is_none()
        {
            return Err(ExploreError::InvalidParameter {
                name: "origin",
                reason: format!("rectangle at {origin:?} of {width} × {height} overflows i32"),
            });
        }
        Ok(Self {
            resolution_m,
            origin,
            width,
            height,
            cells: vec![CellClass::Unknown; n],
        })
    }

    /// Classifies the allocated part of `grid`, padded by one unknown cell on every side (so
    /// free cells at the edge of what was mapped are frontiers). An empty grid gives a 1 × 1
    /// unknown grid at the origin.
    pub fn from_occupancy(
        grid: &OccupancyGrid,
        options: &ClassifyOptions,
    ) -> Result<Self, ExploreError> {
        options.validate()?;
        let b = grid.bounds();
        if b.is_empty() {
            return Self::new(grid.resolution_m(), CellIndex::new(0, 0), 1, 1);
        }
        let origin = CellIndex::new(b.min.x - 1, b.min.y - 1);
        let mut nav = Self::new(
            grid.resolution_m(),
            origin,
            b.width() as usize + 2,
            b.height() as usize + 2,
        )?;
        grid.for_each_known(|cell, l| {
            if let Some(i) = nav.index_of(cell) {
                nav.cells[i] = options.classify(l);
            }
        });
        Ok(nav)
    }

    #[must_use]
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Source-grid index of local cell (0, 0).
    #[must_use]
    pub fn origin(&self) -> CellIndex {
        self.origin
    }

    #[must_use]
    pub fn width(&self) -> usize {
        self.width
    }

    #[must_use]
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of cells (`width × height`).
    #[must_use]
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// Never true (a grid has at least one cell); for clippy's `len_without_is_empty`.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The source-grid cells this grid covers.
    #[must_use]
    pub fn bounds(&self) -> CellBounds {
        CellBounds {
            min: self.origin,
            max: CellIndex::new(
                self.origin.x + self.width as i32 - 1,
                self.origin.y + self.height as i32 - 1,
            ),
        }
    }

    /// All cells, row-major (`index = y_local * width + x_local`).
    #[must_use]
    pub fn cells(&self) -> &[CellClass] {
        &self.cells
    }

    /// Linear index of a source-grid cell, None outside the rectangle.
    #[must_use]
    #[inline]
    pub fn index_of(&self, cell: CellIndex) -> Option<usize> {
        let x = i64::from(cell.x) - i64::from(self.origin.x);
        let y = i64::from(cell.y) - i64::from(self.origin.y);
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return None;
        }
        Some(y as usize * self.width + x as usize)
    }

    /// Source-grid cell of a linear index (no bounds check beyond debug builds).
    #[must_use]
    #[inline]
    pub fn cell_at(&self, index: usize) -> CellIndex {
        CellIndex::new(
            self.origin.x + (index % self.width) as i32,
            self.origin.y + (index / self.width) as i32,
        )
    }

    /// Class of a source-grid cell; unknown outside the rectangle.
    #[must_use]
    #[inline]
    pub fn class(&self, cell: CellIndex) -> CellClass {
        self.index_of(cell)
            .map_or(CellClass::Unknown, |i| self.cells[i])
    }

    /// Sets a cell's class; false (and nothing changes) outside the rectangle.
    pub fn set(&mut self, cell: CellIndex, class: CellClass) -> bool {
        match self.index_of(cell) {
            Some(i) => {
                self.cells[i] = class;
                true
            }
            None => false,
        }
    }

    /// The cell containing a point (metres, grid frame), in the same convention as
    /// [`OccupancyGrid::cell_of`].
    #[must_use]
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> CellIndex {
        CellIndex::new(
            crate::grid::to_cell(x_m / self.resolution_m),
            crate::grid::to_cell(y_m / self.resolution_m),
        )
    }

    /// Centre of a cell in metres (grid frame).
    #[must_use]
    pub fn cell_center_m(&self, cell: CellIndex) -> (f64, f64) {
        (
            (f64::from(cell.x) + 0.5) * self.resolution_m,
            (f64::from(cell.y) + 0.5) * self.resolution_m,
        )
    }

    /// Number of cells of a class.
    #[must_use]
    pub fn count(&self, class: CellClass) -> usize {
        self.cells.iter().filter(|&&c| c == class).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::OccupancyGrid;

    #[test]
    fn classifies_with_padding() {
        let mut g = OccupancyGrid::new(0.1);
        g.update_log_odds(CellIndex::new(3, 4), -1.0, -2.0, 2.0);
        g.update_log_odds(CellIndex::new(5, 4), 1.0, -2.0, 2.0);
        g.update_log_odds(CellIndex::new(6, 4), -0.1, -2.0, 2.0);
        let nav = NavGrid::from_occupancy(&g, &ClassifyOptions::default()).unwrap();
        assert_eq!(nav.class(CellIndex::new(3, 4)), CellClass::Free);
        assert_eq!(nav.class(CellIndex::new(5, 4)), CellClass::Occupied);
        assert_eq!(nav.class(CellIndex::new(6, 4)), CellClass::Unknown);
        assert_eq!(nav.class(CellIndex::new(-1000, 4)), CellClass::Unknown);
        // One tile (32 × 32) plus one cell of padding on each side.
        assert_eq!((nav.width(), nav.height()), (34, 34));
        assert_eq!(nav.origin(), CellIndex::new(-1, -1));
        assert_eq!(nav.count(CellClass::Free), 1);
        let i = nav.index_of(CellIndex::new(5, 4)).unwrap();
        assert_eq!(nav.cell_at(i), CellIndex::new(5, 4));
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(NavGrid::new(0.0, CellIndex::new(0, 0), 3, 3).is_err());
        assert!(NavGrid::new(0.1, CellIndex::new(0, 0), 0, 3).is_err());
        assert!(NavGrid::new(0.1, CellIndex::new(i32::MAX - 1, 0), 3, 3).is_err());
        let bad = ClassifyOptions {
            free_max_log_odds: 0.5,
            occupied_min_log_odds: 0.4,
        };
        let err = NavGrid::from_occupancy(&OccupancyGrid::new(0.1), &bad).unwrap_err();
        assert!(err.to_string().contains("free_max_log_odds"), "{err}");
    }

    #[test]
    fn cell_of_matches_occupancy_grid() {
        let g = OccupancyGrid::new(0.05);
        let nav = NavGrid::new(0.05, CellIndex::new(-10, -10), 20, 20).unwrap();
        for &(x, y) in &[(0.0, 0.0), (-0.01, 0.26), (0.3, -0.49)] {
            assert_eq!(nav.cell_of(x, y), g.cell_of(x, y));
            assert_eq!(
                nav.cell_center_m(nav.cell_of(x, y)),
                g.cell_center_m(g.cell_of(x, y))
            );
        }
    }
}
