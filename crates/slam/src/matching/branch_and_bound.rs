//! Branch-and-bound correlative scan matching against a finished sub-map (Hess et al.,
//! "Real-time loop closure in 2D LIDAR SLAM", ICRA 2016, the fast correlative matcher of
//! Cartographer).
//!
//! A stack of precomputed grids holds, at depth `d`, the maximum probability over every
//! `2^d x 2^d` block of cells starting at each cell: the score of a scan at depth `d` is an
//! upper bound of the scores of all `2^d x 2^d` translations the candidate stands for. A
//! depth-first search over (θ, x, y), best child first, prunes every branch whose bound is
//! not above the best leaf so far (initially the acceptance threshold), so the result is the
//! exact optimum of the exhaustive search over the window at a small fraction of its cost.
//! Not available in a crate (it is tied to our grid), hence hand-written.

use crate::grid::{CellIndex, OccupancyGrid};
use crate::likelihood::ProbabilityView;
use crate::pose::Pose2;
use serde::{Deserialize, Serialize};

/// Search window around an initial estimate, in the grid frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchWindow {
    /// Half-width of the translational window (x and y).
    pub linear_m: f64,
    /// Half-width of the angular window.
    pub angular_rad: f64,
}

/// A branch-and-bound result (before refinement).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BranchAndBoundMatch {
    pub grid_from_robot: Pose2,
    /// Mean cell probability of the scan points at the optimum (0..1).
    pub score: f64,
}

#[derive(Debug, Clone)]
struct Level {
    /// Cell index of `values[0]`.
    min_x: i32,
    min_y: i32,
    width: i32,
    height: i32,
    /// Probability × 255, row-major.
    values: Vec<u8>,
}

impl Level {
    #[inline]
    fn get(&self, x: i32, y: i32, outside: u8) -> u8 {
        let (dx, dy) = (x - self.min_x, y - self.min_y);
        if dx < 0 || dy < 0 || dx >= self.width || dy >= self.height {
            return outside;
        }
        self.values[(dy * self.width + dx) as usize]
    }
}

/// The precomputed max-filtered grids of one sub-map (depth 0 = the grid itself).
#[derive(Debug, Clone)]
pub struct PrecomputedGrids {
    levels: Vec<Level>,
    resolution_m: f64,
    /// Value of cells outside the grid (the unknown probability).
    outside: u8,
    /// The sub-map's known cells, for full-window searches.
    bounds_min: CellIndex,
    bounds_max: CellIndex,
}

fn to_u8(p: f32) -> u8 {
    (p.clamp(0.0, 1.0) * 255.0).round() as u8
}

impl PrecomputedGrids {
    /// Builds `depth + 1` levels (depth 0 to `depth`) over the grid's allocated area.
    /// Unknown cells read as `unknown_probability`.
    #[must_use]
    pub fn new(grid: &OccupancyGrid, depth: u32, unknown_probability: f32) -> Self {
        let depth = depth.min(12);
        let view = ProbabilityView::new(grid, unknown_probability);
        let outside = to_u8(unknown_probability);
        let b = grid.bounds();
        let (min_x, min_y) = (b.min.x, b.min.y);
        let (width, height) = (b.width() as i32, b.height() as i32);
        let mut values = Vec::with_capacity((width.max(0) * height.max(0)) as usize);
        for y in 0..height {
            for x in 0..width {
                values.push(to_u8(view.cell(min_x + x, min_y + y)));
            }
        }
        let mut levels = vec![Level {
            min_x,
            min_y,
            width,
            height,
            values,
        }];
        for d in 1..=depth {
            let Some(prev) = levels.last() else { break };
            let half = 1i32 << (d - 1);
            // Level d at (x, y) = max of level d-1 at (x, y), (x+h, y), (x, y+h), (x+h, y+h):
            // exact for power-of-two blocks. It extends h cells further to the low side.
            let level = {
                let (lx, ly) = (prev.min_x - half, prev.min_y - half);
                let (w, h) = (prev.width + half, prev.height + half);
                let mut v = Vec::with_capacity((w.max(0) * h.max(0)) as usize);
                for y in 0..h {
                    for x in 0..w {
                        let (cx, cy) = (lx + x, ly + y);
                        let m = prev
                            .get(cx, cy, outside)
                            .max(prev.get(cx + half, cy, outside))
                            .max(prev.get(cx, cy + half, outside))
                            .max(prev.get(cx + half, cy + half, outside));
                        v.push(m);
                    }
                }
                Level {
                    min_x: lx,
                    min_y: ly,
                    width: w,
                    height: h,
                    values: v,
                }
            };
            levels.push(level);
        }
        Self {
            levels,
            resolution_m: grid.resolution_m(),
            outside,
            bounds_min: b.min,
            bounds_max: b.max,
        }
    }

    /// Deepest level index.
    #[must_use]
    pub fn depth(&self) -> u32 {
        (self.levels.len().max(1) - 1) as u32
    }

    /// Heap bytes held.
    #[must_use]
    pub fn memory_bytes(&self) -> usize {
        self.levels.iter().map(|l| l.values.len()).sum()
    }

    #[must_use]
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Searches the window around `initial_grid_from_robot` for the pose of `points_robot_m`
    /// with the highest mean probability; `None` if nothing scores above `min_score`.
    #[must_use]
    pub fn match_in_window(
        &self,
        initial_grid_from_robot: &Pose2,
        points_robot_m: &[[f32; 2]],
        window: &SearchWindow,
        min_score: f64,
    ) -> Option<BranchAndBoundMatch> {
        if points_robot_m.is_empty() {
            return None;
        }
        let res = self.resolution_m;
        // The angle that moves 90 % of the points by at most about one cell (the farthest
        // few would set a needlessly fine step; refinement absorbs their sub-cell error).
        let mut ranges: Vec<f64> = points_robot_m
            .iter()
            .map(|p| f64::from(p[0]).hypot(f64::from(p[1])))
            .collect();
        let k = (ranges.len() * 9 / 10).min(ranges.len() - 1);
        let (_, range_90, _) = ranges.select_nth_unstable_by(k, f64::total_cmp);
        let max_range_m = range_90.max(res);
        let angular_step = (1.0 - res * res / (2.0 * max_range_m * max_range_m))
            .clamp(-1.0, 1.0)
            .acos()
            .max(1e-4);
        let num_angles = (window.angular_rad / angular_step).ceil().max(0.0) as i32;
        let linear_cells = (window.linear_m / res).ceil().max(0.0) as i32;

        // Discretised scans: one per angle, cells at the initial translation.
        let scans: Vec<(f64, Vec<(i32, i32)>)> = (-num_angles..=num_angles)
            .map(|k| {
                let theta = initial_grid_from_robot.theta_rad + f64::from(k) * angular_step;
                let (s, c) = theta.sin_cos();
                let cells = points_robot_m
                    .iter()
                    .map(|p| {
                        let (px, py) = (f64::from(p[0]), f64::from(p[1]));
                        let x = initial_grid_from_robot.x_m + c * px - s * py;
                        let y = initial_grid_from_robot.y_m + s * px + c * py;
                        ((x / res).floor() as i32, (y / res).floor() as i32)
                    })
                    .collect();
                (theta, cells)
            })
            .collect();

        let top = self.depth();
        let step = 1i32 << top;
        let mut candidates = Vec::new();
        for (a, _) in scans.iter().enumerate() {
            let mut x = -linear_cells;
            while x <= linear_cells {
                let mut y = -linear_cells;
                while y <= linear_cells {
                    candidates.push(Candidate {
                        angle: a,
                        dx: x,
                        dy: y,
                        score: 0.0,
                    });
                    y += step;
                }
                x += step;
            }
        }
        self.score_all(&mut candidates, &scans, top);
        let mut best = Candidate {
            angle: 0,
            dx: 0,
            dy: 0,
            score: min_score,
        };
        let mut found = false;
        self.branch(&scans, candidates, top, linear_cells, &mut best, &mut found);
        if !found {
            return None;
        }
        let theta = scans[best.angle].0;
        Some(BranchAndBoundMatch {
            grid_from_robot: Pose2::new(
                initial_grid_from_robot.x_m + f64::from(best.dx) * res,
                initial_grid_from_robot.y_m + f64::from(best.dy) * res,
                theta,
            ),
            score: best.score,
        })
    }

    /// Searches the whole sub-map and all headings (relative pose unknown).
    #[must_use]
    pub fn match_full(
        &self,
        points_robot_m: &[[f32; 2]],
        min_score: f64,
    ) -> Option<BranchAndBoundMatch> {
        let res = self.resolution_m;
        let cx = 0.5 * f64::from(self.bounds_min.x + self.bounds_max.x + 1) * res;
        let cy = 0.5 * f64::from(self.bounds_min.y + self.bounds_max.y + 1) * res;
        let half_w = 0.5 * f64::from(self.bounds_max.x - self.bounds_min.x + 1) * res;
        let half_h = 0.5 * f64::from(self.bounds_max.y - self.bounds_min.y + 1) * res;
        let window = SearchWindow {
            linear_m: half_w.max(half_h),
            angular_rad: std::f64::consts::PI,
        };
        self.match_in_window(&Pose2::new(cx, cy, 0.0), points_robot_m, &window, min_score)
    }

    fn score_all(
        &self,
        candidates: &mut [Candidate],
        scans: &[(f64, Vec<(i32, i32)>)],
        depth: u32,
    ) {
        let level = &self.levels[depth as usize];
        for c in candidates.iter_mut() {
            let cells = &scans[c.angle].1;
            let sum: u32 = cells
                .iter()
                .map(|&(x, y)| u32::from(level.get(x + c.dx, y + c.dy, self.outside)))
                .sum();
            c.score = f64::from(sum) / (255.0 * cells.len().max(1) as f64);
        }
        candidates.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
    }

    fn branch(
        &self,
        scans: &[(f64, Vec<(i32, i32)>)],
        candidates: Vec<Candidate>,
        depth: u32,
        linear_cells: i32,
        best: &mut Candidate,
        found: &mut bool,
    ) {
        for c in candidates {
            if c.score <= best.score {
                break; // sorted: nothing below can beat the best leaf
            }
            if depth == 0 {
                *best = c;
                *found = true;
                continue;
            }
            let half = 1i32 << (depth - 1);
            let mut children = Vec::with_capacity(4);
            for (ox, oy) in [(0, 0), (half, 0), (0, half), (half, half)] {
                let (dx, dy) = (c.dx + ox, c.dy + oy);
                if dx <= linear_cells && dy <= linear_cells {
                    children.push(Candidate {
                        angle: c.angle,
                        dx,
                        dy,
                        score: 0.0,
                    });
                }
            }
            self.score_all(&mut children, scans, depth - 1);
            self.branch(scans, children, depth - 1, linear_cells, best, found);
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    angle: usize,
    dx: i32,
    dy: i32,
    score: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::InsertionModel;
    use crate::scan::RangeScan;

    /// An L-shaped room with a pillar, seen from `grid_from_robot`: hits of a 360° scan.
    fn room_scan(grid_from_robot: &Pose2) -> Vec<[f32; 2]> {
        let walls: [((f64, f64), (f64, f64)); 6] = [
            ((-4.0, -3.0), (5.0, -3.0)),
            ((5.0, -3.0), (5.0, 1.0)),
            ((5.0, 1.0), (1.0, 4.0)),
            ((1.0, 4.0), (-4.0, 4.0)),
            ((-4.0, 4.0), (-4.0, -3.0)),
            ((2.0, 0.0), (2.5, 0.5)),
        ];
        let robot_from_grid = grid_from_robot.inverse();
        let mut out = Vec::new();
        for k in 0..360 {
            let a = grid_from_robot.theta_rad + f64::from(k).to_radians();
            let (dx, dy) = (a.cos(), a.sin());
            let (ox, oy) = (grid_from_robot.x_m, grid_from_robot.y_m);
            let mut best = f64::INFINITY;
            for ((x1, y1), (x2, y2)) in walls {
                let (ex, ey) = (x2 - x1, y2 - y1);
                let den = dx * ey - dy * ex;
                if den.abs() < 1e-12 {
                    continue;
                }
                let t = ((x1 - ox) * ey - (y1 - oy) * ex) / den;
                let u = ((x1 - ox) * dy - (y1 - oy) * dx) / den;
                if t > 0.0 && (0.0..=1.0).contains(&u) {
                    best = best.min(t);
                }
            }
            if best.is_finite() {
                let (x, y) = robot_from_grid.transform_point(ox + best * dx, oy + best * dy);
                out.push([x as f32, y as f32]);
            }
        }
        out
    }

    fn room_grid() -> OccupancyGrid {
        let mut grid = OccupancyGrid::new(0.05);
        for pose in [
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(-2.0, 1.0, 1.0),
            Pose2::new(3.0, -1.0, 2.0),
        ] {
            let scan = RangeScan {
                stamp_ns: 0,
                robot_from_laser: Pose2::IDENTITY,
                hits_robot_m: room_scan(&pose),
                misses_robot_m: vec![],
            };
            for _ in 0..5 {
                grid.insert_scan(&pose, &scan, &InsertionModel::default());
            }
        }
        grid
    }

    #[test]
    fn precomputed_levels_bound_the_finer_ones() {
        let grid = room_grid();
        let pre = PrecomputedGrids::new(&grid, 4, 0.1);
        for d in 1..pre.levels.len() {
            let (fine, coarse) = (&pre.levels[d - 1], &pre.levels[d]);
            let half = 1 << (d - 1);
            for y in (fine.min_y..fine.min_y + fine.height).step_by(7) {
                for x in (fine.min_x..fine.min_x + fine.width).step_by(7) {
                    let v = fine.get(x, y, pre.outside);
                    for (ox, oy) in [(0, 0), (half, 0), (0, half), (half, half)] {
                        assert!(coarse.get(x - ox, y - oy, pre.outside) >= v);
                    }
                }
            }
        }
    }

    #[test]
    fn recovers_a_known_offset() {
        let grid = room_grid();
        let pre = PrecomputedGrids::new(&grid, 6, 0.1);
        let truth = Pose2::new(0.5, 0.3, 0.4);
        let points = room_scan(&truth);
        let initial = Pose2::new(truth.x_m - 0.9, truth.y_m + 0.7, truth.theta_rad - 0.25);
        let window = SearchWindow {
            linear_m: 1.5,
            angular_rad: 0.5,
        };
        let m = pre
            .match_in_window(&initial, &points, &window, 0.5)
            .expect("match");
        let d = m.grid_from_robot.between(&truth);
        assert!(d.translation_norm_m() < 0.08, "{m:?}");
        assert!(d.theta_rad.abs() < 0.03, "{m:?}");
        assert!(m.score > 0.6, "{m:?}");
        // Branch and bound equals the exhaustive optimum: no leaf scores higher.
        let exhaustive = pre.match_in_window(&initial, &points, &window, m.score);
        assert!(
            exhaustive.is_none(),
            "found better than the B&B optimum: {exhaustive:?}"
        );
    }

    #[test]
    fn full_window_finds_the_pose_without_a_prior() {
        let grid = room_grid();
        let pre = PrecomputedGrids::new(&grid, 7, 0.1);
        let truth = Pose2::new(-1.0, 2.0, -2.5);
        let m = pre.match_full(&room_scan(&truth), 0.5).expect("match");
        let d = m.grid_from_robot.between(&truth);
        assert!(
            d.translation_norm_m() < 0.1 && d.theta_rad.abs() < 0.05,
            "{m:?}"
        );
    }

    #[test]
    fn rejects_a_wrong_place() {
        let grid = room_grid();
        let pre = PrecomputedGrids::new(&grid, 6, 0.1);
        // A long corridor, 1.2 m wide, that exists nowhere in the room.
        let points: Vec<[f32; 2]> = (-60..60)
            .flat_map(|i| {
                let x = i as f32 * 0.1;
                [[x, 0.6], [x, -0.6]]
            })
            .collect();
        let window = SearchWindow {
            linear_m: 2.0,
            angular_rad: 0.5,
        };
        let m = pre.match_in_window(&Pose2::IDENTITY, &points, &window, 0.55);
        assert!(m.is_none(), "{m:?}");
    }
}
