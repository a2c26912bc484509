//! The global map: every sub-map resampled into one world-frame grid at its optimised pose.
//!
//! Backward mapping: for each world cell inside a sub-map's rotated footprint, the sub-map
//! cell under the world cell's centre (nearest neighbour) contributes its log-odds. Overlapping
//! sub-maps add their evidence (log-odds are additive for independent observations), clamped
//! to `±RENDER_LOG_ODDS_LIMIT` so the sum stays readable as a probability.

use crate::grid::{CellIndex, OccupancyGrid};
use crate::pose::Pose2;
use crate::submap::{Submap, SubmapIndex};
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

/// What [`render`] gives, kept between calls for a caller that renders the same growing set
/// again and again (the explorer, every re-plan): the finished sub-maps' part is kept and
/// only sub-maps finished since are added to it, as long as every kept one is still placed
/// where it was (a pose graph optimisation that moved one starts it afresh); the active
/// sub-maps go onto a copy of it (tiles are shared copy-on-write). The grid equals
/// [`render`]'s, bit for bit: the same sub-maps merged in the same order.
#[derive(Debug, Clone, Default)]
pub struct RenderCache {
    resolution_m: f64,
    /// (index, world_from_submap) of the finished sub-maps in `finished`, in render order.
    placed: Vec<(SubmapIndex, Pose2)>,
    finished: Option<OccupancyGrid>,
}

impl RenderCache {
    /// [`render`] of the finished sub-maps `placed` (index, `world_from_submap`, in render
    /// order; `grid_of` gives the sub-map of an index, asked only for those not drawn yet,
    /// `None` leaves it out) and then the `active` ones.
    pub fn render(
        &mut self,
        placed: &[(SubmapIndex, Pose2)],
        mut grid_of: impl FnMut(SubmapIndex) -> Option<Arc<Submap>>,
        active: &[(Arc<Submap>, Pose2)],
        resolution_m: f64,
    ) -> OccupancyGrid {
        let kept = self.resolution_m.to_bits() == resolution_m.to_bits()
            && self.placed.len() <= placed.len()
            && self.placed.iter().zip(placed).all(|(a, b)| a == b);
        let world = match (&mut self.finished, kept) {
            (Some(world), true) => world,
            (slot, _) => {
                self.placed.clear();
                self.resolution_m = resolution_m;
                slot.insert(OccupancyGrid::new(resolution_m))
            }
        };
        for &(id, world_from_submap) in &placed[self.placed.len()..] {
            // One that cannot be read is left out; the kept list then no longer lines up
            // with `placed`, so the next call draws everything again (and retries it).
            if let Some(submap) = grid_of(id) {
                merge_into(world, &submap.grid, &world_from_submap);
                self.placed.push((id, world_from_submap));
            }
        }
        let mut out = world.clone();
        for (submap, world_from_submap) in active {
            merge_into(&mut out, &submap.grid, world_from_submap);
        }
        out
    }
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

    fn cells(grid: &OccupancyGrid) -> (CellBoundsKey, Vec<(CellIndex, u32)>) {
        let b = grid.bounds();
        let mut out = Vec::new();
        grid.for_each_known(|c, l| out.push((c, l.to_bits())));
        ((b.min.x, b.min.y, b.max.x, b.max.y), out)
    }

    type CellBoundsKey = (i32, i32, i32, i32);

    /// A sub-map with a few overlapping cells of evidence (seeded by `k`).
    fn submap(k: u32) -> Arc<Submap> {
        let mut s = Submap::new(SubmapIndex(k), Pose2::IDENTITY, 0.05, 1024);
        for i in 0..40 {
            let x = 0.05 * f64::from((i * 7 + k * 3) % 60);
            let y = 0.05 * f64::from((i * 11 + k * 5) % 50);
            let c = s.grid.cell_of(x, y);
            s.grid
                .update_log_odds(c, 2.3 - 0.1 * (i % 9) as f32, -5.0, 5.0);
        }
        Arc::new(s)
    }

    #[test]
    fn the_cache_renders_what_render_does_as_sub_maps_finish_and_move() {
        let all: Vec<(Arc<Submap>, Pose2)> = (0..8)
            .map(|k| {
                (
                    submap(k),
                    Pose2::new(0.7 * f64::from(k), 0.2, 0.3 * f64::from(k)),
                )
            })
            .collect();
        let mut cache = RenderCache::default();
        let reads = std::cell::Cell::new(0);
        let cached = |cache: &mut RenderCache, set: &[(Arc<Submap>, Pose2)], n: usize, res| {
            let placed: Vec<_> = set[..n].iter().map(|(s, p)| (s.id, *p)).collect();
            let grid_of = |id: SubmapIndex| {
                reads.set(reads.get() + 1);
                set.iter()
                    .find(|(s, _)| s.id == id)
                    .map(|(s, _)| Arc::clone(s))
            };
            cache.render(&placed, grid_of, &set[n..], res)
        };
        // Two active ones on top of a growing finished prefix.
        for finished in 0..6 {
            let set = &all[..finished + 2];
            let grid = cached(&mut cache, set, finished, 0.1);
            assert_eq!(
                cells(&grid),
                cells(&render(set, 0.1)),
                "{finished} finished"
            );
        }
        // Each finished one was read once, when it was first drawn.
        assert_eq!(reads.get(), 5);
        // An optimisation moved a finished one: drawn afresh, still equal.
        let mut moved = all.clone();
        moved[2].1 = Pose2::new(1.0, 1.0, -0.4);
        let grid = cached(&mut cache, &moved, 6, 0.1);
        assert_eq!(cells(&grid), cells(&render(&moved, 0.1)));
        assert_eq!(reads.get(), 5 + 6);
        // Another resolution: afresh as well.
        let grid = cached(&mut cache, &moved, 6, 0.05);
        assert_eq!(cells(&grid), cells(&render(&moved, 0.05)));
        assert_eq!(reads.get(), 5 + 6 + 6);
        let grid = cached(&mut cache, &moved, 7, 0.05);
        assert_eq!(cells(&grid), cells(&render(&moved, 0.05)));
        assert_eq!(reads.get(), 5 + 6 + 6 + 1);
    }
}
