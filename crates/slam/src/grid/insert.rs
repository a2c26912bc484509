//! Ray insertion: each hit cell gets `hit_log_odds`, each cell a ray crosses before its end
//! gets `miss_log_odds`, every cell at most once per scan (hits win), as in Cartographer's
//! range-data inserter. That "once" matters: without it, rays grazing a wall at a shallow
//! angle erode it, and the cells near the robot become free after a single scan.

use super::{CellBounds, CellIndex, OccupancyGrid, for_each_ray_cell, to_cell};
use crate::pose::Pose2;
use crate::scan::RangeScan;
use serde::{Deserialize, Serialize};

/// Log-odds increments and clamping for inserting range data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InsertionModel {
    /// Added to a cell that holds a return (logit of the hit probability, > 0).
    pub hit_log_odds: f32,
    /// Added to a cell a beam passed through (logit of the miss probability, < 0).
    pub miss_log_odds: f32,
    /// Clamping keeps the map able to change its mind (and bounds the matching score).
    pub min_log_odds: f32,
    pub max_log_odds: f32,
}

impl Default for InsertionModel {
    fn default() -> Self {
        // p(hit) = 0.62, p(miss) = 0.45, clamped to [0.12, 0.92].
        Self {
            hit_log_odds: 0.49,
            miss_log_odds: -0.2,
            min_log_odds: -2.0,
            max_log_odds: 2.44,
        }
    }
}

/// Per-scan "already updated" marks over the scan's bounding box.
struct Marks {
    min_x: i32,
    min_y: i32,
    width: i32,
    height: i32,
    bits: Vec<u64>,
}

impl Marks {
    fn new(b: &CellBounds) -> Self {
        let width = b.max.x - b.min.x + 1;
        let height = b.max.y - b.min.y + 1;
        let n = (i64::from(width) * i64::from(height)).max(0) as usize;
        Self {
            min_x: b.min.x,
            min_y: b.min.y,
            width,
            height,
            bits: vec![0; n.div_ceil(64)],
        }
    }

    /// Marks the cell; true if it was not marked before.
    #[inline]
    fn mark(&mut self, x: i32, y: i32) -> bool {
        let (dx, dy) = (x - self.min_x, y - self.min_y);
        if dx < 0 || dy < 0 || dx >= self.width || dy >= self.height {
            return false;
        }
        let i = (dy as usize) * (self.width as usize) + dx as usize;
        let (w, b) = (i >> 6, 1u64 << (i & 63));
        let fresh = self.bits[w] & b == 0;
        self.bits[w] |= b;
        fresh
    }
}

impl OccupancyGrid {
    /// Inserts a scan seen from `grid_from_robot` (see the module docs for the update rule).
    pub fn insert_scan(
        &mut self,
        grid_from_robot: &Pose2,
        scan: &RangeScan,
        model: &InsertionModel,
    ) {
        let grid_from_laser = grid_from_robot.compose(&scan.robot_from_laser);
        let to_grid =
            |p: &[f32; 2]| grid_from_robot.transform_point(f64::from(p[0]), f64::from(p[1]));
        let hits: Vec<(f64, f64)> = scan.hits_robot_m.iter().map(to_grid).collect();
        let misses: Vec<(f64, f64)> = scan.misses_robot_m.iter().map(to_grid).collect();
        self.insert_rays(
            (grid_from_laser.x_m, grid_from_laser.y_m),
            &hits,
            &misses,
            model,
        );
    }

    /// Inserts rays from `origin_m` (grid frame): `hits` are returns (obstacle at the end),
    /// `misses` are free-space-only ray ends.
    pub fn insert_rays(
        &mut self,
        origin_m: (f64, f64),
        hits: &[(f64, f64)],
        misses: &[(f64, f64)],
        model: &InsertionModel,
    ) {
        let inv = 1.0 / self.resolution_m();
        let (ox, oy) = (origin_m.0 * inv, origin_m.1 * inv);
        let mut bounds = CellBounds {
            min: CellIndex::new(to_cell(ox), to_cell(oy)),
            max: CellIndex::new(to_cell(ox), to_cell(oy)),
        };
        for &(x, y) in hits
            .iter()
            .chain(misses)
            .filter(|p| p.0.is_finite() && p.1.is_finite())
        {
            let c = CellIndex::new(to_cell(x * inv), to_cell(y * inv));
            bounds = bounds.union(&CellBounds { min: c, max: c });
        }
        // Clip to the growth bound: cells outside are dropped anyway, and the marks array
        // must stay small even for absurd input.
        let lim = self.limits();
        let clipped = CellBounds {
            min: CellIndex::new(bounds.min.x.max(lim.min.x), bounds.min.y.max(lim.min.y)),
            max: CellIndex::new(bounds.max.x.min(lim.max.x), bounds.max.y.min(lim.max.y)),
        };
        if clipped.is_empty() {
            self.clipped_updates += (hits.len() + misses.len()) as u64;
            return;
        }
        self.ensure_cells(&clipped);
        let mut marks = Marks::new(&clipped);
        let (lo, hi) = (model.min_log_odds, model.max_log_odds);
        for &(x, y) in hits {
            let c = CellIndex::new(to_cell(x * inv), to_cell(y * inv));
            if !clipped.contains(c) {
                self.clipped_updates += 1;
                continue;
            }
            if marks.mark(c.x, c.y) {
                self.update_log_odds(c, model.hit_log_odds, lo, hi);
            }
            if model.hit_log_odds > 0.0 {
                self.add_hit_point(x, y);
            }
        }
        if model.miss_log_odds == 0.0 {
            return;
        }
        // Rays are clipped to the growth bound so that absurd endpoints cost nothing.
        let bx = (f64::from(lim.min.x), f64::from(lim.max.x) + 1.0);
        let by = (f64::from(lim.min.y), f64::from(lim.max.y) + 1.0);
        for (i, &(x, y)) in hits.iter().chain(misses).enumerate() {
            let Some((sx, sy, ex, ey, end_clipped)) =
                clip_segment(ox, oy, x * inv, y * inv, bx, by)
            else {
                continue;
            };
            let include_end = i >= hits.len() || end_clipped;
            for_each_ray_cell(sx, sy, ex, ey, include_end, |cx, cy| {
                if marks.mark(cx, cy) {
                    self.update_log_odds(CellIndex::new(cx, cy), model.miss_log_odds, lo, hi);
                }
            });
        }
    }
}

/// Liang-Barsky clipping of a segment to `[x.0, x.1) × [y.0, y.1)` (shrunk by a hair so
/// the clipped end lies inside). Returns the clipped segment and whether its end moved;
/// None when it misses the box or has a non-finite coordinate.
fn clip_segment(
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
    bx: (f64, f64),
    by: (f64, f64),
) -> Option<(f64, f64, f64, f64, bool)> {
    if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
        return None;
    }
    const EPS: f64 = 1e-6;
    let (xmin, xmax, ymin, ymax) = (bx.0, bx.1 - EPS, by.0, by.1 - EPS);
    let (dx, dy) = (x1 - x0, y1 - y0);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, x0 - xmin),
        (dx, xmax - x0),
        (-dy, y0 - ymin),
        (dy, ymax - y0),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    Some((
        x0 + t0 * dx,
        y0 + t0 * dy,
        x0 + t1 * dx,
        y0 + t1 * dy,
        t1 < 1.0,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(hits: Vec<[f32; 2]>, misses: Vec<[f32; 2]>) -> RangeScan {
        RangeScan {
            stamp_ns: 0,
            robot_from_laser: Pose2::IDENTITY,
            hits_robot_m: hits,
            misses_robot_m: misses,
        }
    }

    #[test]
    fn hit_and_free_space() {
        let mut g = OccupancyGrid::new(0.1);
        let m = InsertionModel::default();
        g.insert_scan(
            &Pose2::IDENTITY,
            &scan(vec![[1.05, 0.05]], vec![[0.05, 0.55]]),
            &m,
        );
        assert_eq!(g.log_odds(CellIndex::new(10, 0)), m.hit_log_odds);
        for x in 0..10 {
            if x == 0 {
                continue;
            }
            assert_eq!(
                g.log_odds(CellIndex::new(x, 0)),
                m.miss_log_odds,
                "cell {x}"
            );
        }
        // Origin cell updated once though two rays start there.
        assert_eq!(g.log_odds(CellIndex::new(0, 0)), m.miss_log_odds);
        assert_eq!(
            g.log_odds(CellIndex::new(0, 5)),
            m.miss_log_odds,
            "miss end is free"
        );
        assert_eq!(g.log_odds(CellIndex::new(11, 0)), 0.0);
    }

    #[test]
    fn endpoint_mean_keeps_the_sub_cell_position() {
        let mut g = OccupancyGrid::new(0.1);
        let m = InsertionModel::default();
        g.insert_scan(&Pose2::IDENTITY, &scan(vec![[1.03, 0.07]], vec![]), &m);
        g.insert_scan(&Pose2::IDENTITY, &scan(vec![[1.01, 0.05]], vec![]), &m);
        let (x, y) = g.hit_mean_m(CellIndex::new(10, 0)).unwrap_or_default();
        assert!(
            (x - 1.02).abs() < 1e-6 && (y - 0.06).abs() < 1e-6,
            "{x} {y}"
        );
        assert_eq!(g.hit_mean_m(CellIndex::new(5, 0)), None, "free cell");
    }

    #[test]
    fn hit_wins_over_grazing_ray() {
        let mut g = OccupancyGrid::new(0.1);
        let m = InsertionModel::default();
        // The ray to the far point passes through the near hit's cell.
        g.insert_scan(
            &Pose2::IDENTITY,
            &scan(vec![[0.55, 0.05], [1.05, 0.05]], vec![]),
            &m,
        );
        assert_eq!(g.log_odds(CellIndex::new(5, 0)), m.hit_log_odds);
    }

    #[test]
    fn pose_is_applied() {
        let mut g = OccupancyGrid::new(0.1);
        let m = InsertionModel::default();
        let pose = Pose2::new(2.0, 3.0, std::f64::consts::FRAC_PI_2);
        g.insert_scan(&pose, &scan(vec![[1.0, 0.0]], vec![]), &m);
        assert_eq!(g.log_odds(g.cell_of(2.0, 4.0)), m.hit_log_odds);
    }

    #[test]
    fn repeated_insertion_saturates() {
        let mut g = OccupancyGrid::new(0.1);
        let m = InsertionModel::default();
        for _ in 0..50 {
            g.insert_scan(&Pose2::IDENTITY, &scan(vec![[1.05, 0.05]], vec![]), &m);
        }
        assert_eq!(g.log_odds(CellIndex::new(10, 0)), m.max_log_odds);
        assert_eq!(g.log_odds(CellIndex::new(5, 0)), m.min_log_odds);
    }

    #[test]
    fn far_points_are_clipped_not_allocated() {
        let mut g = OccupancyGrid::with_max_extent(0.1, 64);
        g.insert_scan(
            &Pose2::IDENTITY,
            &scan(vec![[1e9, 0.0], [f32::NAN, 0.0]], vec![]),
            &InsertionModel::default(),
        );
        assert!(g.num_tiles() <= 4);
        assert!(g.clipped_updates() >= 1);
    }
}
