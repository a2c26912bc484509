//! The scan likelihood used for matching and for particle weights: the occupancy
//! probability of the sub-map at each scan point, read per cell (correlative search) or
//! bicubically interpolated with its gradient (refinement), as Cartographer's scan matchers
//! do, with one change: free cells read like unknown ones (`floor_probability`). Otherwise a
//! wall has free cells on the robot's side and unknown cells behind it, the interpolated
//! ridge is lopsided, and refinement drags every scan a fraction of a cell toward the robot
//! (measured: 2.6 cm on a synthetic room after four scans).

use crate::grid::{CellIndex, OccupancyGrid};
use std::sync::LazyLock;

const TABLE_RANGE: f32 = 8.0;
const TABLE_SIZE: usize = 4097;
const TABLE_SCALE: f32 = (TABLE_SIZE - 1) as f32 / (2.0 * TABLE_RANGE);

/// Sigmoid of log-odds in [-8, 8] (beyond: clamped), 4096 steps: the matcher reads millions
/// of cells per scan and `exp` would dominate.
static SIGMOID: LazyLock<Vec<f32>> = LazyLock::new(|| {
    (0..TABLE_SIZE)
        .map(|i| {
            let l = i as f32 / TABLE_SCALE - TABLE_RANGE;
            1.0 / (1.0 + (-l).exp())
        })
        .collect()
});

/// Read-only view of a grid as occupancy probabilities for matching.
#[derive(Debug, Clone, Copy)]
pub struct ProbabilityView<'a> {
    grid: &'a OccupancyGrid,
    floor_probability: f32,
    table: &'a [f32],
    inv_resolution: f64,
}

impl<'a> ProbabilityView<'a> {
    #[must_use]
    /// `floor_probability` is read for unknown and free cells (log-odds ≤ 0).
    pub fn new(grid: &'a OccupancyGrid, floor_probability: f32) -> Self {
        Self {
            grid,
            floor_probability,
            table: &SIGMOID,
            inv_resolution: 1.0 / grid.resolution_m(),
        }
    }

    #[must_use]
    pub fn grid(&self) -> &'a OccupancyGrid {
        self.grid
    }

    /// Occupancy probability of the cell; `floor_probability` for unknown and free cells.
    #[must_use]
    #[inline]
    pub fn cell(&self, x: i32, y: i32) -> f32 {
        let l = self.grid.log_odds(CellIndex::new(x, y));
        if l <= 0.0 {
            return self.floor_probability;
        }
        let i = ((l + TABLE_RANGE) * TABLE_SCALE) as isize;
        self.table[i.clamp(0, TABLE_SIZE as isize - 1) as usize]
    }

    /// Probability at the cell containing a point (grid frame, metres).
    #[must_use]
    #[inline]
    pub fn at_m(&self, x_m: f64, y_m: f64) -> f32 {
        let c = self.grid.cell_of(x_m, y_m);
        self.cell(c.x, c.y)
    }

    /// Bicubic (Catmull-Rom) interpolation through the cell centres: value and gradient in
    /// 1/m at a point of the grid frame.
    #[must_use]
    pub fn interpolate(&self, x_m: f64, y_m: f64) -> (f64, f64, f64) {
        let u = x_m * self.inv_resolution - 0.5;
        let v = y_m * self.inv_resolution - 0.5;
        let (iu, iv) = (u.floor(), v.floor());
        let (fu, fv) = (u - iu, v - iv);
        let (ix, iy) = (iu as i32, iv as i32);
        let mut rows = [0.0f64; 4];
        let mut drows = [0.0f64; 4];
        for (k, row) in rows.iter_mut().enumerate() {
            let y = iy - 1 + k as i32;
            let p = [
                f64::from(self.cell(ix - 1, y)),
                f64::from(self.cell(ix, y)),
                f64::from(self.cell(ix + 1, y)),
                f64::from(self.cell(ix + 2, y)),
            ];
            let (val, d) = cubic(p, fu);
            *row = val;
            drows[k] = d;
        }
        let (value, dv) = cubic(rows, fv);
        let (du, _) = cubic(drows, fv);
        (value, du * self.inv_resolution, dv * self.inv_resolution)
    }
}

/// Catmull-Rom segment between p1 and p2 at t in [0, 1): value and derivative in t.
#[inline]
fn cubic(p: [f64; 4], t: f64) -> (f64, f64) {
    let a = -0.5 * p[0] + 1.5 * p[1] - 1.5 * p[2] + 0.5 * p[3];
    let b = p[0] - 2.5 * p[1] + 2.0 * p[2] - 0.5 * p[3];
    let c = -0.5 * p[0] + 0.5 * p[2];
    let d = p[1];
    (
        ((a * t + b) * t + c) * t + d,
        (3.0 * a * t + 2.0 * b) * t + c,
    )
}

/// The nearest endpoint mean of an occupied cell within `radius_cells` cells (Chebyshev) of
/// the cell containing `(x_m, y_m)`: `(mean_x, mean_y, squared distance)`.
#[must_use]
#[inline]
pub fn nearest_hit_mean(
    grid: &OccupancyGrid,
    x_m: f64,
    y_m: f64,
    radius_cells: i32,
) -> Option<(f64, f64, f64)> {
    nearest_hit_cell(grid, x_m, y_m, radius_cells).map(|(mx, my, d2, _)| (mx, my, d2))
}

/// [`nearest_hit_mean`] with the cell the mean belongs to.
#[inline]
fn nearest_hit_cell(
    grid: &OccupancyGrid,
    x_m: f64,
    y_m: f64,
    radius_cells: i32,
) -> Option<(f64, f64, f64, CellIndex)> {
    let c = grid.cell_of(x_m, y_m);
    let mut best: Option<(f64, f64, f64, CellIndex)> = None;
    for dy in -radius_cells..=radius_cells {
        for dx in -radius_cells..=radius_cells {
            let cell = CellIndex::new(c.x + dx, c.y + dy);
            if let Some((mx, my)) = grid.hit_mean_m(cell) {
                let d2 = (mx - x_m) * (mx - x_m) + (my - y_m) * (my - y_m);
                if best.is_none_or(|b| d2 < b.2) {
                    best = Some((mx, my, d2, cell));
                }
            }
        }
    }
    best
}

/// A scan point's partner in the map: the nearest endpoint mean and, where the endpoint
/// means around it lie on a line (a wall), that line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HitPair {
    /// The nearest endpoint mean (grid frame, metres) and its squared distance.
    pub mean_m: (f64, f64),
    pub d2: f64,
    /// The local wall: a point on it (the centroid of the endpoint means fitted) and its
    /// unit normal; None where the means do not form a line (corners, clutter, too few).
    pub line: Option<((f64, f64), (f64, f64))>,
}

/// [`nearest_hit_mean`], plus the line through the endpoint means of the 3 × 3 cells around
/// the nearest one when they are collinear enough: at least 3 means, and the smaller
/// eigenvalue of their scatter at most `max_planarity` times the larger (0 = never a line).
#[must_use]
#[inline]
pub fn nearest_hit_line(
    grid: &OccupancyGrid,
    x_m: f64,
    y_m: f64,
    radius_cells: i32,
    max_planarity: f64,
) -> Option<HitPair> {
    let (mx, my, d2, nc) = nearest_hit_cell(grid, x_m, y_m, radius_cells)?;
    let mut pair = HitPair {
        mean_m: (mx, my),
        d2,
        line: None,
    };
    if max_planarity <= 0.0 {
        return Some(pair);
    }
    // Scatter of the endpoint means around the nearest one's cell, relative to that mean
    // (keeps the sums small and exact).
    let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0);
    for dy in -1..=1 {
        for dx in -1..=1 {
            if let Some((qx, qy)) = grid.hit_mean_m(CellIndex::new(nc.x + dx, nc.y + dy)) {
                let (ux, uy) = (qx - mx, qy - my);
                n += 1.0;
                sx += ux;
                sy += uy;
                sxx += ux * ux;
                sxy += ux * uy;
                syy += uy * uy;
            }
        }
    }
    if n < 3.0 {
        return Some(pair);
    }
    let (cx, cy) = (sx / n, sy / n);
    let a = sxx / n - cx * cx;
    let b = sxy / n - cx * cy;
    let d = syy / n - cy * cy;
    let half_tr = 0.5 * (a + d);
    let disc = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let (l_max, l_min) = (half_tr + disc, (half_tr - disc).max(0.0));
    if l_max.is_nan() || l_max <= 0.0 || l_min > max_planarity * l_max {
        return Some(pair);
    }
    // Major axis at angle φ = ½·atan2(2b, a − d); the normal is perpendicular to it.
    let phi = 0.5 * (2.0 * b).atan2(a - d);
    let (s, co) = phi.sin_cos();
    pair.line = Some(((mx + cx, my + cy), (-s, co)));
    Some(pair)
}

/// GMapping-style endpoint log-likelihood of scan points (grid frame, metres): each point
/// contributes -min(d², d_max²) / 2σ², d the distance to the nearest endpoint mean.
#[must_use]
pub fn endpoint_log_likelihood(
    grid: &OccupancyGrid,
    points_grid_m: impl Iterator<Item = (f64, f64)>,
    sigma_m: f64,
    radius_cells: i32,
) -> f64 {
    let d_max = (f64::from(radius_cells) + 0.5) * grid.resolution_m();
    let d2_max = d_max * d_max;
    let k = -0.5 / (sigma_m * sigma_m);
    points_grid_m
        .map(|(x, y)| {
            k * nearest_hit_mean(grid, x, y, radius_cells).map_or(d2_max, |n| n.2.min(d2_max))
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::CellIndex;

    #[test]
    fn table_matches_sigmoid() {
        let mut g = OccupancyGrid::new(0.1);
        for (i, l) in [0.01f32, 0.3, 1.0, 2.5, 20.0].iter().enumerate() {
            let c = CellIndex::new(i as i32, 0);
            g.update_log_odds(c, *l, -30.0, 30.0);
            let v = ProbabilityView::new(&g, 0.1);
            assert!(
                (v.cell(c.x, c.y) - g.probability(c)).abs() < 2e-3,
                "l = {l}"
            );
        }
        g.update_log_odds(CellIndex::new(50, 0), -1.0, -30.0, 30.0);
        assert_eq!(ProbabilityView::new(&g, 0.1).cell(100, 100), 0.1, "unknown");
        assert_eq!(ProbabilityView::new(&g, 0.1).cell(50, 0), 0.1, "free");
    }

    #[test]
    fn interpolation_hits_cell_centres_and_gradient_is_consistent() {
        let mut g = OccupancyGrid::new(0.1);
        for x in -5..5 {
            for y in -5..5 {
                g.update_log_odds(
                    CellIndex::new(x, y),
                    0.1 * x as f32 + 0.05 * y as f32 + 0.8,
                    -30.0,
                    30.0,
                );
            }
        }
        let v = ProbabilityView::new(&g, 0.1);
        let (cx, cy) = g.cell_center_m(CellIndex::new(1, 2));
        assert!((v.interpolate(cx, cy).0 - f64::from(v.cell(1, 2))).abs() < 1e-6);
        let (x, y, h) = (0.013, -0.071, 1e-5);
        let (_, gx, gy) = v.interpolate(x, y);
        let nx = (v.interpolate(x + h, y).0 - v.interpolate(x - h, y).0) / (2.0 * h);
        let ny = (v.interpolate(x, y + h).0 - v.interpolate(x, y - h).0) / (2.0 * h);
        assert!(
            (gx - nx).abs() < 1e-4 && (gy - ny).abs() < 1e-4,
            "{gx} {nx} {gy} {ny}"
        );
    }
}
