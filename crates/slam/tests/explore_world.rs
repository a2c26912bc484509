//! Synthetic grid worlds for the exploration tests: a truth grid built from rectangles, an
//! ideal range sensor (ray casting on the truth, revealing cells within range into an
//! occupancy grid), and a disc-robot collision check.

use meshslam_slam::Pose2;
use meshslam_slam::explore::{CellClass, NavGrid};
use meshslam_slam::grid::{CellIndex, OccupancyGrid, for_each_ray_cell};

pub const RES_M: f64 = 0.1;

/// A truth world of `w_m × h_m` metres: free inside, walls on the border, plus the given
/// wall rectangles `(x0, y0, x1, y1)` in metres (filled).
pub fn world(w_m: f64, h_m: f64, walls: &[(f64, f64, f64, f64)]) -> NavGrid {
    let (w, h) = (
        (w_m / RES_M).round() as usize,
        (h_m / RES_M).round() as usize,
    );
    let mut nav = NavGrid::new(RES_M, CellIndex::new(0, 0), w, h).unwrap();
    for i in 0..nav.len() {
        let c = nav.cell_at(i);
        let border = c.x == 0 || c.y == 0 || c.x == w as i32 - 1 || c.y == h as i32 - 1;
        let (x, y) = nav.cell_center_m(c);
        let wall = walls
            .iter()
            .any(|&(x0, y0, x1, y1)| x >= x0 && x <= x1 && y >= y0 && y <= y1);
        nav.set(
            c,
            if border || wall {
                CellClass::Occupied
            } else {
                CellClass::Free
            },
        );
    }
    nav
}

/// Reveals what an ideal 360° range sensor at `pose` sees of `truth` into `map`: cells
/// along each ray become free until the first occupied cell, which becomes occupied.
pub fn sense(truth: &NavGrid, map: &mut OccupancyGrid, pose: &Pose2, range_m: f64, rays: usize) {
    let (ox, oy) = (pose.x_m / RES_M, pose.y_m / RES_M);
    let r = range_m / RES_M;
    for k in 0..rays {
        let a = 2.0 * std::f64::consts::PI * k as f64 / rays as f64;
        let mut hit = false;
        for_each_ray_cell(ox, oy, ox + r * a.cos(), oy + r * a.sin(), true, |x, y| {
            if hit {
                return;
            }
            let c = CellIndex::new(x, y);
            match truth.class(c) {
                CellClass::Occupied => {
                    hit = true;
                    map.update_log_odds(c, 2.0, -2.0, 2.0);
                }
                CellClass::Free => {
                    map.update_log_odds(c, -2.0, -2.0, 2.0);
                }
                CellClass::Unknown => hit = true,
            }
        });
    }
}

/// True when a disc of `radius_m` at `(x, y)` overlaps an occupied truth cell.
pub fn collides(truth: &NavGrid, x_m: f64, y_m: f64, radius_m: f64) -> bool {
    let c = truth.cell_of(x_m, y_m);
    let k = (radius_m / RES_M).ceil() as i32 + 1;
    for dy in -k..=k {
        for dx in -k..=k {
            let n = CellIndex::new(c.x + dx, c.y + dy);
            if truth.class(n) != CellClass::Occupied {
                continue;
            }
            // Distance from the point to the cell's square.
            let (x0, y0) = (f64::from(n.x) * RES_M, f64::from(n.y) * RES_M);
            let px = x_m.clamp(x0, x0 + RES_M);
            let py = y_m.clamp(y0, y0 + RES_M);
            if (px - x_m).hypot(py - y_m) < radius_m {
                return true;
            }
        }
    }
    false
}
