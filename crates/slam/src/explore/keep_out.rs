//! Keep-out discs: areas no path and no frontier goal may enter (the operator's danger
//! zones). The one place that knows them is the [`Costmap`](super::costmap::Costmap): it
//! takes a list of discs ([`Costmap::with_keep_out`](super::costmap::Costmap::with_keep_out))
//! and makes every cell whose centre is closer than `radius_m + robot_radius_m` to a
//! disc's centre lethal (the robot's footprint stays out, not only its centre), so the
//! searches, shortcutting and frontier detection avoid them with no code of their own.
//!
//! A robot that is already inside a disc (the zone was marked around it, or the map
//! moved) plans its way out with [`escape_path`]: the cheapest path to the nearest
//! traversable cell that never goes deeper into the discs than where it starts.

use std::collections::BinaryHeap;

use super::costmap::Costmap;
use super::navgrid::CellClass;
use super::search::{NEIGHBOURS, Open};
use super::{ExploreError, non_negative};
use crate::grid::CellIndex;
use serde::{Deserialize, Serialize};

/// A disc robots keep out of, in the frame of the grid it is applied to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KeepOutDisc {
    pub x_m: f64,
    pub y_m: f64,
    pub radius_m: f64,
}

impl KeepOutDisc {
    pub fn validate(&self) -> Result<(), ExploreError> {
        if !(self.x_m.is_finite() && self.y_m.is_finite()) {
            return Err(ExploreError::InvalidParameter {
                name: "keep_out.x_m/y_m",
                reason: format!("must be finite, got ({}, {})", self.x_m, self.y_m),
            });
        }
        non_negative("keep_out.radius_m", self.radius_m)
    }

    /// How far a point is inside the disc grown by `margin_m` (≤ 0: outside).
    #[must_use]
    pub fn depth_m(&self, x_m: f64, y_m: f64, margin_m: f64) -> f64 {
        self.radius_m + margin_m - (x_m - self.x_m).hypot(y_m - self.y_m)
    }
}

/// True when some segment of `path` (metres) passes closer than `radius_m + margin_m` to
/// a disc's centre (a single point: when that point does).
#[must_use]
pub fn path_enters(path: &[(f64, f64)], discs: &[KeepOutDisc], margin_m: f64) -> bool {
    let near = |d: &KeepOutDisc, a: (f64, f64), b: (f64, f64)| {
        let (vx, vy) = (b.0 - a.0, b.1 - a.1);
        let len2 = vx * vx + vy * vy;
        let t = if len2 > 0.0 {
            (((d.x_m - a.0) * vx + (d.y_m - a.1) * vy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        d.depth_m(a.0 + t * vx, a.1 + t * vy, margin_m) > 0.0
    };
    discs.iter().any(|d| match path {
        [] => false,
        [p] => near(d, *p, *p),
        _ => path.windows(2).any(|w| near(d, w[0], w[1])),
    })
}

/// Per cell of a grid: how deep its centre lies inside the discs grown by `margin_m`
/// (the deepest disc; 0 outside every disc).
pub(crate) fn depth_field(
    costmap_nav: &super::navgrid::NavGrid,
    discs: &[KeepOutDisc],
    margin_m: f64,
) -> Vec<f32> {
    let nav = costmap_nav;
    let mut depth = vec![0.0f32; nav.len()];
    let (w, h) = (nav.width() as i64, nav.height() as i64);
    let origin = nav.origin();
    for d in discs {
        let reach = d.radius_m + margin_m;
        let lo = nav.cell_of(d.x_m - reach, d.y_m - reach);
        let hi = nav.cell_of(d.x_m + reach, d.y_m + reach);
        let x0 = (i64::from(lo.x) - i64::from(origin.x)).clamp(0, w);
        let x1 = (i64::from(hi.x) - i64::from(origin.x) + 1).clamp(0, w);
        let y0 = (i64::from(lo.y) - i64::from(origin.y)).clamp(0, h);
        let y1 = (i64::from(hi.y) - i64::from(origin.y) + 1).clamp(0, h);
        for y in y0..y1 {
            for x in x0..x1 {
                let i = (y * w + x) as usize;
                let (cx, cy) = nav.cell_center_m(nav.cell_at(i));
                let dd = d.depth_m(cx, cy, margin_m);
                if dd > 0.0 {
                    depth[i] = depth[i].max(dd as f32);
                }
            }
        }
    }
    depth
}

/// Step cost multiplier of a cell on the way out that is too close to a wall to plan
/// through normally (the way out may have to scrape past one).
const ESCAPE_NEAR_WALL_COST: f64 = 10.0;

/// The way out of the keep-out discs for a robot whose centre is in cell `start`: the
/// cells from `start` to the nearest (by step cost) traversable cell, crossing only cells
/// that are no obstacle and lie no deeper in the discs than `start`. None when `start` is
/// not inside a disc, outside the grid, or has no way out within `max_expansions` cells.
#[must_use]
pub fn escape_path(
    costmap: &Costmap,
    start: CellIndex,
    max_expansions: usize,
) -> Option<Vec<CellIndex>> {
    let nav = costmap.nav();
    let s = nav.index_of(start)?;
    let start_depth = costmap.keep_out_depth_at(s);
    if start_depth <= 0.0 {
        return None;
    }
    let (w, h) = (nav.width() as i64, nav.height() as i64);
    let mut cost = vec![f64::INFINITY; nav.len()];
    let mut parent = vec![usize::MAX; nav.len()];
    let mut heap = BinaryHeap::new();
    cost[s] = 0.0;
    heap.push(Open {
        f: 0.0,
        h: 0.0,
        index: s,
    });
    let mut expanded = 0usize;
    while let Some(Open { f: c, index: i, .. }) = heap.pop() {
        if c > cost[i] {
            continue;
        }
        if costmap.multiplier_at(i).is_finite() {
            let mut cells = vec![nav.cell_at(i)];
            let mut j = i;
            while parent[j] != usize::MAX {
                j = parent[j];
                cells.push(nav.cell_at(j));
            }
            cells.reverse();
            return Some(cells);
        }
        expanded += 1;
        if expanded > max_expansions {
            return None;
        }
        let (x, y) = (i as i64 % w, i as i64 / w);
        for &(dx, dy, step) in &NEIGHBOURS {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                continue;
            }
            let n = (ny * w + nx) as usize;
            let open = |k: usize| nav.cells()[k] != CellClass::Occupied;
            if !open(n) || costmap.keep_out_depth_at(n) > start_depth {
                continue;
            }
            // No corner cutting past an obstacle.
            if dx != 0 && dy != 0 && !(open((y * w + nx) as usize) && open((ny * w + x) as usize)) {
                continue;
            }
            let m = costmap.base_multiplier_at(n);
            let m = if m.is_finite() {
                f64::from(m)
            } else {
                ESCAPE_NEAR_WALL_COST
            };
            let next = c + step * m;
            if next < cost[n] {
                cost[n] = next;
                parent[n] = i;
                heap.push(Open {
                    f: next,
                    h: 0.0,
                    index: n,
                });
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::costmap::CostmapOptions;
    use crate::explore::frontier::{FrontierOptions, detect_frontiers};
    use crate::explore::goal::{GoalKind, PlanOptions, RobotMode, RobotState, plan_goals};
    use crate::explore::navgrid::NavGrid;
    use crate::pose::Pose2;

    const ROBOT_RADIUS_M: f64 = 0.15;

    /// A walled room of `w × h` cells (0.1 m) whose columns from `unknown_from` on are
    /// unknown (a frontier there).
    fn room(w: usize, h: usize, unknown_from: usize) -> NavGrid {
        let mut nav = NavGrid::new(0.1, CellIndex::new(0, 0), w, h).unwrap();
        for i in 0..nav.len() {
            let c = nav.cell_at(i);
            let class = if c.x == 0 || c.y == 0 || c.y == h as i32 - 1 {
                CellClass::Occupied
            } else if (c.x as usize) < unknown_from {
                CellClass::Free
            } else {
                CellClass::Unknown
            };
            nav.set(c, class);
        }
        nav
    }

    fn costmap(nav: NavGrid, discs: &[KeepOutDisc]) -> Costmap {
        let opts = CostmapOptions {
            robot_radius_m: ROBOT_RADIUS_M,
            inflation_radius_m: 0.3,
            ..CostmapOptions::default()
        };
        Costmap::with_keep_out(nav, &opts, discs).unwrap()
    }

    fn robot(x_m: f64, y_m: f64, mode: RobotMode) -> RobotState {
        RobotState {
            map_from_robot: Pose2::new(x_m, y_m, 0.0),
            mode,
            home_m: (0.5, 1.5),
            previous_goal_m: None,
        }
    }

    /// Smallest distance from the disc's centre to the polyline (sampled every 1 cm).
    fn closest_approach_m(path: &[(f64, f64)], d: &KeepOutDisc) -> f64 {
        let mut best = f64::INFINITY;
        for w in path.windows(2) {
            let n = ((w[1].0 - w[0].0).hypot(w[1].1 - w[0].1) / 0.01)
                .ceil()
                .max(1.0) as usize;
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let (x, y) = (
                    w[0].0 + t * (w[1].0 - w[0].0),
                    w[0].1 + t * (w[1].1 - w[0].1),
                );
                best = best.min((x - d.x_m).hypot(y - d.y_m));
            }
        }
        best
    }

    #[test]
    fn a_path_goes_around_a_disc_it_would_cross() {
        let disc = KeepOutDisc {
            x_m: 3.0,
            y_m: 1.5,
            radius_m: 0.6,
        };
        let to = RobotMode::GoTo { x_m: 5.5, y_m: 1.5 };
        let plan = |discs: &[KeepOutDisc]| {
            let cm = costmap(room(60, 30, 60), discs);
            let goals = plan_goals(&cm, &[], &[robot(0.5, 1.5, to)], &PlanOptions::default());
            goals.unwrap().remove(0)
        };
        let straight = plan(&[]);
        assert_eq!(straight.kind, GoalKind::GoTo);
        assert!(closest_approach_m(&straight.waypoints_m, &disc) < 0.1);
        let around = plan(&[disc]);
        assert_eq!(around.kind, GoalKind::GoTo);
        let last = around.waypoints_m.last().copied().unwrap();
        assert!((last.0 - 5.55).abs() < 0.11 && (last.1 - 1.55).abs() < 0.11);
        // The footprint stays out: centre at least radius + robot radius away (less a
        // half-cell of discretisation).
        let closest = closest_approach_m(&around.waypoints_m, &disc);
        assert!(closest >= 0.6 + ROBOT_RADIUS_M - 0.05, "closest {closest}");
        assert!(path_enters(&straight.waypoints_m, &[disc], ROBOT_RADIUS_M));
        assert!(!path_enters(&around.waypoints_m, &[disc], 0.0));
        assert!(around.path_cost > straight.path_cost);
    }

    #[test]
    fn a_frontier_inside_a_disc_is_not_chosen() {
        // Unknown from x = 4 m: the frontier is the column at x = 3.9 m.
        let nav = room(60, 30, 40);
        let open = costmap(nav.clone(), &[]);
        let frontiers = detect_frontiers(&open, &FrontierOptions::default()).unwrap();
        assert_eq!(frontiers.len(), 1);
        let disc = KeepOutDisc {
            x_m: 3.9,
            y_m: 1.5,
            radius_m: 2.0,
        };
        let cm = costmap(nav, &[disc]);
        let frontiers = detect_frontiers(&cm, &FrontierOptions::default()).unwrap();
        for f in &frontiers {
            for c in &f.cells {
                assert!(!cm.in_keep_out(*c), "frontier cell {c:?} in the disc");
            }
            assert!(!cm.in_keep_out(f.representative));
        }
        let goals = plan_goals(
            &cm,
            &frontiers,
            &[robot(0.5, 1.5, RobotMode::Explore)],
            &PlanOptions::default(),
        )
        .unwrap();
        assert_eq!(goals[0].kind, GoalKind::NoReachableFrontier);
    }

    #[test]
    fn a_robot_inside_a_disc_plans_its_way_out_never_deeper() {
        let disc = KeepOutDisc {
            x_m: 3.0,
            y_m: 1.5,
            radius_m: 0.8,
        };
        let cm = costmap(room(60, 30, 60), &[disc]);
        // Off-centre inside the disc: the way out is to the right, away from the centre.
        let (sx, sy) = (3.3, 1.5);
        let (cx, cy) = cm.nav().cell_center_m(cm.nav().cell_of(sx, sy));
        let start_depth = disc.depth_m(cx, cy, ROBOT_RADIUS_M);
        assert!(start_depth > 0.0);
        for mode in [RobotMode::GoTo { x_m: 0.5, y_m: 1.5 }, RobotMode::Explore] {
            let goals = plan_goals(&cm, &[], &[robot(sx, sy, mode)], &PlanOptions::default());
            let g = goals.unwrap().remove(0);
            let want = match mode {
                RobotMode::Explore => GoalKind::LeaveKeepOut,
                _ => GoalKind::GoTo,
            };
            assert_eq!(g.kind, want);
            assert!(g.waypoints_m.len() >= 2, "{g:?}");
            let mut left = false;
            for &(x, y) in &g.waypoints_m {
                let depth = disc.depth_m(x, y, ROBOT_RADIUS_M);
                if left {
                    assert!(depth <= 0.0, "back into the disc at ({x}, {y})");
                } else {
                    assert!(depth <= start_depth + 1e-9, "deeper at ({x}, {y})");
                    left = depth <= 0.0;
                }
            }
            assert!(left, "never left the disc: {:?}", g.waypoints_m);
        }
    }
}
