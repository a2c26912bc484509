//! Sub-maps: local occupancy grids anchored at a pose of the local frame. Local SLAM inserts
//! a fixed number of scans into each; once finished a sub-map is immutable and shared
//! (`Arc<Submap>`): it is what global SLAM matches against and what robots exchange.
//!
//! A finished sub-map has one exact form, [`FinishedCells`]: log-odds in steps of
//! [`FINISHED_LOG_ODDS_STEP`] and the endpoint mean of every occupied cell as an offset
//! from its centre in 1/254 of a cell. Global SLAM takes the grid rebuilt from it
//! ([`Submap::into_finished`]), the wire carries exactly these numbers and every receiver
//! rebuilds the same grid from them ([`FinishedCells::to_grid`]), so the producer's grid,
//! every copy and a grid read back from a store are bit for bit one grid.

use crate::grid::{CellIndex, InsertionModel, OccupancyGrid};
use crate::pose::Pose2;
use crate::scan::RangeScan;
use serde::{Deserialize, Serialize};

/// Index of a sub-map within one robot's trajectory (0, 1, 2, ... in creation order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct SubmapIndex(pub u32);

/// How sub-maps are cut.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SubmapOptions {
    /// Scans inserted into a sub-map before it is finished. Two sub-maps are active at a
    /// time; a new one starts when the newest has half this many, so every scan lands in two
    /// sub-maps and a finished sub-map always has an overlapping successor.
    pub num_range_data: u32,
    /// Side of the square a sub-map may grow to, in cells (bounded growth).
    pub max_extent_cells: u32,
}

impl Default for SubmapOptions {
    fn default() -> Self {
        Self {
            num_range_data: 90,
            max_extent_cells: 4096,
        }
    }
}

/// A local grid anchored at `local_from_submap`; the grid is in the sub-map frame.
#[derive(Debug, Clone)]
pub struct Submap {
    pub id: SubmapIndex,
    pub local_from_submap: Pose2,
    pub grid: OccupancyGrid,
    pub num_scans: u32,
    pub finished: bool,
}

impl Submap {
    /// An empty sub-map anchored at `local_from_submap`.
    #[must_use]
    pub fn new(
        id: SubmapIndex,
        local_from_submap: Pose2,
        resolution_m: f64,
        max_extent_cells: u32,
    ) -> Self {
        Self {
            id,
            local_from_submap,
            grid: OccupancyGrid::with_max_extent(resolution_m, max_extent_cells),
            num_scans: 0,
            finished: false,
        }
    }

    /// Inserts a scan taken at `local_from_robot` (local frame) and counts it.
    pub fn insert_scan(
        &mut self,
        local_from_robot: &Pose2,
        scan: &RangeScan,
        model: &InsertionModel,
    ) {
        let submap_from_robot = self.local_from_submap.between(local_from_robot);
        self.grid.insert_scan(&submap_from_robot, scan, model);
        self.num_scans += 1;
    }
}

/// Log-odds of one step of a finished sub-map's cells: they hold `round(log_odds / step)`
/// as `i8` (±127 steps = ±6.35). The wire's `LOG_ODDS_STEP` (a test in the agent keeps the
/// two equal).
pub const FINISHED_LOG_ODDS_STEP: f32 = 0.05;
/// Steps of an endpoint mean's offset from its cell centre per cell side: ±127 steps
/// cover ±half a cell (0.2 mm at 5 cm).
pub const HIT_OFFSET_STEPS_PER_CELL: f64 = 254.0;
/// The offset of an occupied cell that has no endpoint mean.
pub const NO_HIT_OFFSET: [i8; 2] = [i8::MIN, i8::MIN];

/// A log-odds value in steps of [`FINISHED_LOG_ODDS_STEP`] (saturating; NaN is unknown).
#[must_use]
pub fn log_odds_to_steps(log_odds: f32) -> i8 {
    // `as` saturates and maps NaN to 0.
    #[allow(clippy::cast_possible_truncation)]
    let q = (log_odds / FINISHED_LOG_ODDS_STEP).round() as i8;
    q
}

/// The log-odds of `steps` steps.
#[must_use]
pub fn steps_to_log_odds(steps: i8) -> f32 {
    f32::from(steps) * FINISHED_LOG_ODDS_STEP
}

/// The exact form of a finished sub-map's grid (see the module docs): what the wire
/// carries and what a finished grid is rebuilt from.
#[derive(Debug, Clone, PartialEq)]
pub struct FinishedCells {
    /// The grid's resolution as the wire carries it.
    pub resolution_m: f32,
    /// Cell of `log_odds_steps[0]`; the box spans every cell with a non-zero step.
    pub min_cell: CellIndex,
    pub width: u32,
    pub height: u32,
    /// Row-major, `width * height`.
    pub log_odds_steps: Vec<i8>,
    /// One per cell with a positive step, in row-major order (or none at all): the
    /// endpoint mean's offset from the cell centre in `resolution / 254`, or
    /// [`NO_HIT_OFFSET`].
    pub hit_offsets: Vec<[i8; 2]>,
}

impl FinishedCells {
    /// The grid in its exact form; `None` when no cell has a non-zero step.
    #[must_use]
    pub fn of_grid(grid: &OccupancyGrid) -> Option<Self> {
        let (mut min_x, mut min_y, mut max_x, mut max_y) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
        grid.for_each_known(|c, l| {
            if log_odds_to_steps(l) != 0 {
                min_x = min_x.min(c.x);
                min_y = min_y.min(c.y);
                max_x = max_x.max(c.x);
                max_y = max_y.max(c.y);
            }
        });
        if min_x > max_x {
            return None;
        }
        let width = (i64::from(max_x) - i64::from(min_x) + 1).unsigned_abs();
        let height = (i64::from(max_y) - i64::from(min_y) + 1).unsigned_abs();
        let width = u32::try_from(width).ok()?;
        let height = u32::try_from(height).ok()?;
        let res = grid.resolution_m();
        let mut steps = Vec::with_capacity(width as usize * height as usize);
        let mut offsets = Vec::new();
        for y in min_y..=max_y {
            for x in min_x..=max_x {
                let cell = CellIndex::new(x, y);
                let q = log_odds_to_steps(grid.log_odds(cell));
                steps.push(q);
                if q > 0 {
                    offsets.push(grid.hit_mean_m(cell).map_or(NO_HIT_OFFSET, |(mx, my)| {
                        let (cx, cy) = grid.cell_center_m(cell);
                        let step = |d: f64| {
                            #[allow(clippy::cast_possible_truncation)]
                            let q = (d / res * HIT_OFFSET_STEPS_PER_CELL)
                                .round()
                                .clamp(-127.0, 127.0) as i8;
                            q
                        };
                        [step(mx - cx), step(my - cy)]
                    }));
                }
            }
        }
        // No mean anywhere is no offsets at all (a grid rebuilt without them).
        if offsets.iter().all(|o| *o == NO_HIT_OFFSET) {
            offsets = Vec::new();
        }
        #[allow(clippy::cast_possible_truncation)]
        let resolution_m = res as f32;
        Some(Self {
            resolution_m,
            min_cell: CellIndex::new(min_x, min_y),
            width,
            height,
            log_odds_steps: steps,
            hit_offsets: offsets,
        })
    }

    /// The finished grid these cells describe (frozen; resolution `f64::from(resolution_m)`).
    /// Offsets beyond the occupied cells are ignored (the wire checks their count).
    #[must_use]
    pub fn to_grid(&self) -> OccupancyGrid {
        let res = f64::from(self.resolution_m);
        let (x0, y0) = (self.min_cell.x, self.min_cell.y);
        let w = i32::try_from(self.width).unwrap_or(i32::MAX);
        let h = i32::try_from(self.height).unwrap_or(i32::MAX);
        let reach = [x0, y0, x0.saturating_add(w), y0.saturating_add(h)]
            .into_iter()
            .map(i32::unsigned_abs)
            .max()
            .unwrap_or(0);
        let mut grid =
            OccupancyGrid::with_max_extent(res, reach.saturating_mul(2).saturating_add(2));
        let mut offsets = self.hit_offsets.iter();
        let width = self.width.max(1);
        let cell_steps = res / HIT_OFFSET_STEPS_PER_CELL;
        for (i, &q) in self.log_odds_steps.iter().enumerate() {
            if q == 0 {
                continue;
            }
            let i = u32::try_from(i).unwrap_or(u32::MAX);
            let cell = CellIndex::new(
                x0.saturating_add_unsigned(i % width),
                y0.saturating_add_unsigned(i / width),
            );
            grid.update_log_odds(cell, steps_to_log_odds(q), f32::MIN, f32::MAX);
            if q > 0
                && let Some(&[ox, oy]) = offsets.next()
                && [ox, oy] != NO_HIT_OFFSET
            {
                #[allow(clippy::cast_possible_truncation)]
                let (dx, dy) = (
                    (f64::from(ox) * cell_steps) as f32,
                    (f64::from(oy) * cell_steps) as f32,
                );
                grid.set_hit_offset(cell, dx, dy);
            }
        }
        grid.freeze();
        grid
    }

    /// Heap bytes of the cells and offsets.
    #[must_use]
    pub fn heap_bytes(&self) -> usize {
        self.log_odds_steps.capacity() + 2 * self.hit_offsets.capacity()
    }
}

impl Submap {
    /// This sub-map finished, in its exact form: the grid rebuilt from its
    /// [`FinishedCells`] (frozen), so it is the grid every copy of it has.
    #[must_use]
    pub fn into_finished(self) -> Self {
        let grid = match FinishedCells::of_grid(&self.grid) {
            Some(cells) => cells.to_grid(),
            None => {
                #[allow(clippy::cast_possible_truncation)]
                let res = f64::from(self.grid.resolution_m() as f32);
                let mut g = OccupancyGrid::with_max_extent(res, 2);
                g.freeze();
                g
            }
        };
        Self {
            id: self.id,
            local_from_submap: self.local_from_submap,
            grid,
            num_scans: self.num_scans,
            finished: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn insertion_uses_the_submap_frame() {
        let mut s = Submap::new(
            SubmapIndex(3),
            Pose2::new(10.0, 0.0, std::f64::consts::FRAC_PI_2),
            0.05,
            1024,
        );
        let scan = RangeScan {
            stamp_ns: 0,
            robot_from_laser: Pose2::IDENTITY,
            hits_robot_m: vec![[1.0, 0.0]],
            misses_robot_m: vec![],
        };
        // Robot at local (10, 0) facing +y: the hit is at local (10, 1) = sub-map (1, 0).
        s.insert_scan(
            &Pose2::new(10.0, 0.0, std::f64::consts::FRAC_PI_2),
            &scan,
            &InsertionModel::default(),
        );
        assert!(s.grid.log_odds(s.grid.cell_of(1.0, 0.0)) > 0.0);
        assert_eq!(s.num_scans, 1);
    }

    /// A finished sub-map from real insertions (walls with endpoint means, free space).
    fn inserted() -> Submap {
        let mut s = Submap::new(SubmapIndex(1), Pose2::new(0.3, -0.2, 0.1), 0.05, 1024);
        for k in 0..20 {
            let t = f64::from(k) * 0.05;
            let scan = RangeScan {
                stamp_ns: 0,
                robot_from_laser: Pose2::IDENTITY,
                hits_robot_m: (0..60)
                    .map(|i| {
                        let a = f64::from(i) * 0.1 - 3.0;
                        [
                            (2.0 * a.cos() + 0.013 * t) as f32,
                            (2.0 * a.sin() - 0.007 * t) as f32,
                        ]
                    })
                    .collect(),
                misses_robot_m: vec![[0.0, 3.5]],
            };
            s.insert_scan(
                &Pose2::new(t, 0.5 * t, 0.02 * t),
                &scan,
                &InsertionModel::default(),
            );
        }
        s
    }

    #[test]
    fn the_finished_form_is_exact_and_a_fixed_point() {
        let raw = inserted();
        let cells = FinishedCells::of_grid(&raw.grid).unwrap();
        assert!(!cells.hit_offsets.is_empty());
        assert!(cells.hit_offsets.iter().all(|o| *o != NO_HIT_OFFSET));
        let finished = raw.clone().into_finished();
        assert!(finished.finished && finished.grid.is_frozen());
        // Rebuilding from its own cells gives the same cells and the same grid, read for
        // read (what a receiver and a store read-back get).
        let again = FinishedCells::of_grid(&finished.grid).unwrap();
        assert_eq!(again, cells);
        let rebuilt = again.to_grid();
        let b = finished.grid.bounds();
        assert_eq!(rebuilt.bounds(), b);
        assert_eq!(
            rebuilt.resolution_m().to_bits(),
            finished.grid.resolution_m().to_bits()
        );
        let mut occupied = 0;
        for y in b.min.y - 2..=b.max.y + 2 {
            for x in b.min.x - 2..=b.max.x + 2 {
                let c = CellIndex::new(x, y);
                assert_eq!(
                    rebuilt.log_odds(c).to_bits(),
                    finished.grid.log_odds(c).to_bits()
                );
                assert_eq!(rebuilt.hit_mean_m(c), finished.grid.hit_mean_m(c));
                // Within 1/254 of a cell of the live endpoint mean.
                if let Some((mx, my)) = raw.grid.hit_mean_m(c)
                    && log_odds_to_steps(raw.grid.log_odds(c)) > 0
                {
                    let (fx, fy) = finished.grid.hit_mean_m(c).unwrap();
                    assert!((fx - mx).abs() < 0.05 / 254.0 && (fy - my).abs() < 0.05 / 254.0);
                    occupied += 1;
                }
            }
        }
        assert!(occupied > 50, "{occupied}");
        // Log-odds: the nearest step.
        raw.grid.for_each_known(|c, l| {
            assert!((finished.grid.log_odds(c) - l).abs() <= FINISHED_LOG_ODDS_STEP / 2.0 + 1e-6);
        });
    }

    #[test]
    fn steps_round_trip() {
        for q in i8::MIN..=i8::MAX {
            assert_eq!(log_odds_to_steps(steps_to_log_odds(q)), q);
        }
        assert_eq!(log_odds_to_steps(f32::NAN), 0);
        assert_eq!(log_odds_to_steps(100.0), 127);
    }
}
