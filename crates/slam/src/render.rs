//! The global map: every sub-map resampled into one world-frame grid at its optimised pose.
//!
//! Backward mapping: for each world cell inside a sub-map's rotated footprint, the sub-map
//! cell under the world cell's centre (nearest neighbour) contributes its log-odds. Overlapping
//! sub-maps add their evidence (log-odds are additive for independent observations), clamped
//! to `±RENDER_LOG_ODDS_LIMIT` so the sum stays readable as a probability.

use crate::grid::{CellIndex, OccupancyGrid};
use crate::pose::Pose2;
use crate::submap::Submap;
use std::sync::Arc;

/// Clamp of the merged log-odds (probability 0.9997).
pub const RENDER_LOG_ODDS_LIMIT: f32 = 8.0;

/// Merges `(sub-map, world_from_submap)` pairs into a grid of the given resolution.
#[must_use]
pub fn render(submaps: &[(Arc<Submap>, Pose2)], resolution_m: f64) -> OccupancyGrid {
    let mut world = OccupancyGrid::new(resolution_m);
    for (submap, world_from_submap) in submaps {
        merge_into(&mut world, &submap.grid, world_from_submap);
    }
    world
}

/// Adds `grid` (placed at `world_from_grid`) into `world`.
pub fn merge_into(world: &mut OccupancyGrid, grid: &OccupancyGrid, world_from_grid: &Pose2) {
    let b = grid.bounds();
    if b.is_empty() {
        return;
    }
    let res = grid.resolution_m();
    let (x0, y0) = (f64::from(b.min.x) * res, f64::from(b.min.y) * res);
    let (x1, y1) = (f64::from(b.max.x + 1) * res, f64::from(b.max.y + 1) * res);
    let corners = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)]
        .map(|(x, y)| world_from_grid.transform_point(x, y));
    let (mut min_x, mut min_y, mut max_x, mut max_y) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for (x, y) in corners {
        min_x = min_x.min(x);
        min_y = min_y.min(y);
        max_x = max_x.max(x);
        max_y = max_y.max(y);
    }
    let lo = world.cell_of(min_x, min_y);
    let hi = world.cell_of(max_x, max_y);
    let grid_from_world = world_from_grid.inverse();
    let limit = RENDER_LOG_ODDS_LIMIT;
    for cy in lo.y..=hi.y {
        for cx in lo.x..=hi.x {
            let cell = CellIndex::new(cx, cy);
            let (wx, wy) = world.cell_center_m(cell);
            let (gx, gy) = grid_from_world.transform_point(wx, wy);
            let source = grid.cell_of(gx, gy);
            if !b.contains(source) {
                continue;
            }
            let l = grid.log_odds(source);
            if l != 0.0 {
                world.update_log_odds(cell, l, -limit, limit);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::submap::SubmapIndex;

    #[test]
    fn a_cell_lands_where_the_pose_puts_it() {
        let mut s = Submap::new(SubmapIndex(0), Pose2::IDENTITY, 0.05, 1024);
        let c = s.grid.cell_of(1.0, 0.0);
        s.grid.update_log_odds(c, 2.0, -5.0, 5.0);
        let pose = Pose2::new(10.0, 5.0, std::f64::consts::FRAC_PI_2);
        let map = render(&[(Arc::new(s), pose)], 0.05);
        // Sub-map cell [1.0, 1.05) x [0, 0.05) -> world (9.95, 10.0] x [6.0, 6.05).
        assert!(map.log_odds(map.cell_of(9.975, 6.025)) > 1.0);
        assert!(map.log_odds(map.cell_of(10.025, 6.025)).abs() < 1e-6);
        assert!(map.log_odds(map.cell_of(11.0, 5.0)).abs() < 1e-6);
    }

    #[test]
    fn overlapping_evidence_adds_and_is_clamped() {
        let mut s = Submap::new(SubmapIndex(0), Pose2::IDENTITY, 0.05, 1024);
        let c = s.grid.cell_of(0.3, 0.3);
        s.grid.update_log_odds(c, 3.0, -5.0, 5.0);
        let s = Arc::new(s);
        let map = render(
            &[
                (Arc::clone(&s), Pose2::IDENTITY),
                (Arc::clone(&s), Pose2::IDENTITY),
            ],
            0.05,
        );
        assert!((map.log_odds(map.cell_of(0.3, 0.3)) - 6.0).abs() < 1e-5);
        let many: Vec<_> = (0..5).map(|_| (Arc::clone(&s), Pose2::IDENTITY)).collect();
        let map = render(&many, 0.05);
        assert!((map.log_odds(map.cell_of(0.3, 0.3)) - RENDER_LOG_ODDS_LIMIT).abs() < 1e-5);
    }
}
