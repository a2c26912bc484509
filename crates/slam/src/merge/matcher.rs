//! Inter-robot matching of two sub-maps with no prior on their relative pose.
//!
//! Per sub-map, once: its occupied cells as a point cloud (sub-cell endpoint means, voxel
//! thinned, centred on their centroid so the angular step suits the cloud's radius) and a
//! coarse pyramid level (the grid max-pooled to `coarse_resolution_m`) with its
//! branch-and-bound max grids. Per pair: a branch-and-bound search of the source's coarse
//! cloud in the target's coarse level over all headings and the whole overlap; if it passes
//! `coarse_min_score`, a branch-and-bound search at the sub-map resolution in a window of
//! a few coarse cells and steps around it, then refinement on the interpolated target. A
//! match is accepted when at least `min_overlap` of the source's points land on observed
//! cells of the target and those score a mean probability of `min_score` (free space
//! reads low, so points in the target's free space count against it), and the same holds
//! the other way round (`min_reverse_score`) at the inverse pose.

use super::options::InterMatchOptions;
use crate::grid::{CellIndex, OccupancyGrid};
use crate::likelihood::ProbabilityView;
use crate::matching::RefineOptions;
use crate::matching::branch_and_bound::{PrecomputedGrids, SearchWindow};
use crate::matching::refine;
use crate::pose::Pose2;
use crate::submap::Submap;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// A sub-map prepared for inter-robot matching (see the module docs).
#[derive(Debug, Clone)]
pub struct PreparedSubmap {
    pub submap: Arc<Submap>,
    /// Centroid of the occupied points, sub-map frame.
    centroid_m: (f64, f64),
    /// Points relative to the centroid (axes of the sub-map frame), two thinnings.
    coarse_points_m: Vec<[f32; 2]>,
    fine_points_m: Vec<[f32; 2]>,
    /// Largest distance of a point from the centroid.
    radius_m: f64,
    coarse: PrecomputedGrids,
    /// Half-extent and centre of the coarse level's known cells, sub-map frame.
    coarse_center_m: (f64, f64),
    coarse_half_extent_m: f64,
}

/// A match of sub-map `a` (source) against sub-map `b` (target).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairMatch {
    pub a_from_b: Pose2,
    pub score: f64,
    pub reverse_score: f64,
}

impl PreparedSubmap {
    /// Prepares a sub-map; `None` when it has fewer than `min_points` occupied points.
    #[must_use]
    pub fn new(submap: Arc<Submap>, options: &InterMatchOptions) -> Option<Self> {
        let grid = &submap.grid;
        let mut raw: Vec<(f64, f64)> = Vec::new();
        grid.for_each_known(|cell, l| {
            if l > options.occupied_log_odds {
                raw.push(
                    grid.hit_mean_m(cell)
                        .unwrap_or_else(|| grid.cell_center_m(cell)),
                );
            }
        });
        let fine = thin(&raw, f64::from(options.fine_voxel_m));
        if fine.len() < options.min_points.max(1) {
            return None;
        }
        let n = fine.len() as f64;
        let cx = fine.iter().map(|p| p.0).sum::<f64>() / n;
        let cy = fine.iter().map(|p| p.1).sum::<f64>() / n;
        let centred = |pts: &[(f64, f64)]| -> Vec<[f32; 2]> {
            pts.iter()
                .map(|&(x, y)| [(x - cx) as f32, (y - cy) as f32])
                .collect()
        };
        let radius_m = fine
            .iter()
            .map(|&(x, y)| (x - cx).hypot(y - cy))
            .fold(0.0, f64::max);
        let coarse_grid = max_pool(grid, options.coarse_resolution_m);
        let b = coarse_grid.bounds();
        let r = coarse_grid.resolution_m();
        let coarse_center_m = (
            0.5 * f64::from(b.min.x + b.max.x + 1) * r,
            0.5 * f64::from(b.min.y + b.max.y + 1) * r,
        );
        let coarse_half_extent_m = 0.5 * f64::from(b.width().max(b.height())) * r;
        let coarse = PrecomputedGrids::new(
            &coarse_grid,
            options.coarse_depth,
            options.unknown_probability,
        );
        Some(Self {
            coarse_points_m: centred(&thin(&raw, f64::from(options.coarse_voxel_m))),
            fine_points_m: centred(&fine),
            centroid_m: (cx, cy),
            radius_m,
            coarse,
            coarse_center_m,
            coarse_half_extent_m,
            submap,
        })
    }

    /// Number of (fine) points of the cloud.
    #[must_use]
    pub fn num_points(&self) -> usize {
        self.fine_points_m.len()
    }

    /// Heap bytes held (coarse max grids and points).
    #[must_use]
    pub fn memory_bytes(&self) -> usize {
        self.coarse.memory_bytes() + 8 * (self.coarse_points_m.len() + self.fine_points_m.len())
    }

    fn submap_from_centroid(&self) -> Pose2 {
        Pose2::new(self.centroid_m.0, self.centroid_m.1, 0.0)
    }
}

/// Matches `a`'s points into `b` (see the module docs); `None` unless every threshold holds.
#[must_use]
pub fn match_pair(
    a: &PreparedSubmap,
    b: &PreparedSubmap,
    options: &InterMatchOptions,
) -> Option<PairMatch> {
    // Coarse: any heading; the centroid of `a` anywhere over `b` plus half `a`'s radius.
    let window = SearchWindow {
        linear_m: b.coarse_half_extent_m + 0.5 * a.radius_m,
        angular_rad: std::f64::consts::PI,
    };
    let centre = Pose2::new(b.coarse_center_m.0, b.coarse_center_m.1, 0.0);
    let coarse = b.coarse.match_in_window(
        &centre,
        &a.coarse_points_m,
        &window,
        options.coarse_min_score,
    )?;
    // Fine: the sub-map's own grid, a few coarse cells and angular steps around.
    let fine_grids = PrecomputedGrids::new(
        &b.submap.grid,
        options.fine_depth,
        options.unknown_probability,
    );
    let coarse_step_rad = angular_step(options.coarse_resolution_m, a.radius_m);
    let fine_window = SearchWindow {
        linear_m: 1.5 * options.coarse_resolution_m,
        angular_rad: 2.0 * coarse_step_rad,
    };
    let fine = fine_grids.match_in_window(
        &coarse.grid_from_robot,
        &a.fine_points_m,
        &fine_window,
        options.fine_min_score,
    )?;
    let view_b = ProbabilityView::new(&b.submap.grid, options.unknown_probability);
    let refine_options = RefineOptions {
        translation_weight: 0.1,
        rotation_weight: 0.1,
        ..RefineOptions::default()
    };
    let refined = refine::refine(
        &view_b,
        &fine.grid_from_robot,
        &fine.grid_from_robot,
        &a.fine_points_m,
        &refine_options,
    );
    // Keep the refined pose unless it slid out of the fine search's basin.
    let jump = fine.grid_from_robot.between(&refined.grid_from_robot);
    let res = b.submap.grid.resolution_m();
    let b_from_centroid_a =
        if jump.translation_norm_m() <= 2.0 * res && jump.theta_rad.abs() <= 0.05 {
            refined.grid_from_robot
        } else {
            fine.grid_from_robot
        };
    let b_from_a = b_from_centroid_a * a.submap_from_centroid().inverse();
    let (score, overlap) = known_score(&view_b, &b_from_centroid_a, &a.fine_points_m);
    if score < options.min_score || overlap < options.min_overlap {
        return None;
    }
    // Reverse: b's points in a.
    let a_from_b = b_from_a.inverse();
    let view_a = ProbabilityView::new(&a.submap.grid, options.unknown_probability);
    let a_from_centroid_b = a_from_b * b.submap_from_centroid();
    let (reverse_score, reverse_overlap) =
        known_score(&view_a, &a_from_centroid_b, &b.fine_points_m);
    if reverse_score < options.min_reverse_score || reverse_overlap < options.min_overlap {
        return None;
    }
    Some(PairMatch {
        a_from_b,
        score,
        reverse_score,
    })
}

/// `points` placed at `grid_from_points`: the mean cell probability of those that land on
/// observed cells (free space reads low: a contradiction), and the share that does.
fn known_score(
    view: &ProbabilityView<'_>,
    grid_from_points: &Pose2,
    points: &[[f32; 2]],
) -> (f64, f64) {
    let grid = view.grid();
    let (mut sum, mut known) = (0.0, 0usize);
    for p in points {
        let (x, y) = grid_from_points.transform_point(f64::from(p[0]), f64::from(p[1]));
        let cell = grid.cell_of(x, y);
        if grid.is_known(cell) {
            known += 1;
            sum += f64::from(view.cell(cell.x, cell.y));
        }
    }
    if known == 0 {
        return (0.0, 0.0);
    }
    (
        sum / known as f64,
        known as f64 / points.len().max(1) as f64,
    )
}

/// The branch-and-bound angular step for a cloud of this radius at this resolution.
fn angular_step(resolution_m: f64, radius_m: f64) -> f64 {
    let r = radius_m.max(resolution_m);
    (1.0 - resolution_m * resolution_m / (2.0 * r * r))
        .clamp(-1.0, 1.0)
        .acos()
        .max(1e-4)
}

/// One point per voxel (the first in input order, which is the grid's deterministic order).
fn thin(points: &[(f64, f64)], voxel_m: f64) -> Vec<(f64, f64)> {
    let mut seen = BTreeSet::new();
    points
        .iter()
        .copied()
        .filter(|&(x, y)| seen.insert(((x / voxel_m).floor() as i64, (y / voxel_m).floor() as i64)))
        .collect()
}

/// The grid at a coarser resolution, each coarse cell holding the largest log-odds of the
/// fine cells it covers (an upper bound, as the pyramid of branch and bound needs).
#[must_use]
pub fn max_pool(grid: &OccupancyGrid, resolution_m: f64) -> OccupancyGrid {
    let fine = grid.resolution_m();
    let factor = (resolution_m / fine).round().max(1.0) as i32;
    let mut cells: BTreeMap<CellIndex, f32> = BTreeMap::new();
    grid.for_each_known(|cell, l| {
        let c = CellIndex::new(cell.x.div_euclid(factor), cell.y.div_euclid(factor));
        cells.entry(c).and_modify(|v| *v = v.max(l)).or_insert(l);
    });
    let mut coarse = OccupancyGrid::new(fine * f64::from(factor));
    for (cell, l) in cells {
        coarse.update_log_odds(cell, l, -f32::MAX, f32::MAX);
    }
    coarse
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_pool_keeps_the_largest_value() {
        let mut g = OccupancyGrid::new(0.05);
        g.update_log_odds(CellIndex::new(0, 0), 1.0, -5.0, 5.0);
        g.update_log_odds(CellIndex::new(3, 3), 2.0, -5.0, 5.0);
        g.update_log_odds(CellIndex::new(4, 0), -1.0, -5.0, 5.0);
        g.update_log_odds(CellIndex::new(-1, 0), 0.5, -5.0, 5.0);
        let c = max_pool(&g, 0.2);
        assert!((c.resolution_m() - 0.2).abs() < 1e-12);
        assert!((c.log_odds(CellIndex::new(0, 0)) - 2.0).abs() < 1e-6);
        assert!((c.log_odds(CellIndex::new(1, 0)) + 1.0).abs() < 1e-6);
        assert!((c.log_odds(CellIndex::new(-1, 0)) - 0.5).abs() < 1e-6);
    }
}
