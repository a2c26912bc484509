//! One planning cycle: each robot's goal and the waypoints to it, from the current map.
//! The master calls [`plan_goals`] with every robot it reaches; a robot cut off from the
//! master calls it with itself alone, which is the per-robot fallback (its best frontier by
//! the same cost). Robots in return-home or go-to-point mode are planned to their point and
//! take no part in the task split. A robot standing inside a keep-out disc of the costmap
//! is planned from the disc's nearest exit, its way out first ([`escape_path`]).

use super::assign::{TaskWeights, split_tasks};
use super::costmap::Costmap;
use super::frontier::Frontier;
use super::keep_out::escape_path;
use super::search::{DistanceField, PlanError, astar, distance_field};
use super::smooth::{DEFAULT_SHORTCUT_WINDOW, shortcut_path};
use super::{ExploreError, non_negative};
use crate::grid::CellIndex;
use crate::pose::Pose2;
use serde::{Deserialize, Serialize};

/// What a robot has been told to do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RobotMode {
    /// Take part in the frontier task split.
    Explore,
    /// Drive back to the robot's home point.
    ReturnHome,
    /// Drive to a point (metres, map frame).
    GoTo { x_m: f64, y_m: f64 },
    /// Stay where it is.
    Hold,
}

/// A robot as the planner sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotState {
    /// Pose in the frame of the costmap's grid.
    pub map_from_robot: Pose2,
    pub mode: RobotMode,
    /// Home / dock point (metres, map frame).
    pub home_m: (f64, f64),
    /// The frontier goal of the previous cycle, if any (to keep goals stable as the map
    /// grows).
    pub previous_goal_m: Option<(f64, f64)>,
}

/// Planning parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanOptions {
    pub weights: TaskWeights,
    /// Node budget of every search (cells expanded).
    pub max_expansions: usize,
    /// How far a robot whose centre is in the inflated zone looks for a cell to plan from.
    pub escape_radius_m: f64,
    /// A frontier within this distance of a robot's previous goal costs `keep_goal_bonus`
    /// less for that robot (hysteresis against goal flapping).
    pub keep_goal_radius_m: f64,
    pub keep_goal_bonus: f64,
    /// The task split uses at most this many frontiers (largest gain first).
    pub max_frontiers: usize,
    /// How far ahead path shortcutting looks (cells).
    pub shortcut_window: usize,
}

impl Default for PlanOptions {
    fn default() -> Self {
        Self {
            weights: TaskWeights::default(),
            max_expansions: 4_000_000,
            escape_radius_m: 0.5,
            keep_goal_radius_m: 0.5,
            keep_goal_bonus: 2.0,
            max_frontiers: 64,
            shortcut_window: DEFAULT_SHORTCUT_WINDOW,
        }
    }
}

impl PlanOptions {
    pub fn validate(&self) -> Result<(), ExploreError> {
        self.weights.validate()?;
        non_negative("escape_radius_m", self.escape_radius_m)?;
        non_negative("keep_goal_radius_m", self.keep_goal_radius_m)?;
        non_negative("keep_goal_bonus", self.keep_goal_bonus)?;
        if self.max_expansions == 0 || self.max_frontiers == 0 {
            return Err(ExploreError::InvalidParameter {
                name: "max_expansions/max_frontiers",
                reason: "must be >= 1".into(),
            });
        }
        Ok(())
    }
}

/// What a robot's goal is.
#[derive(Debug, Clone, PartialEq)]
pub enum GoalKind {
    /// Explore the frontier with this index in the list given to [`plan_goals`];
    /// `shared` when another robot was sent to the same frontier (more robots than
    /// frontiers).
    Frontier {
        index: usize,
        shared: bool,
    },
    ReturnHome,
    GoTo,
    Hold,
    /// No frontier is left that this robot can reach: exploration is over for it.
    NoReachableFrontier,
    /// The robot's point goal (or its own cell) cannot be planned.
    Failed(PlanError),
    /// The robot stands inside a keep-out disc and has no other goal (nothing reachable
    /// to explore, or its point cannot be planned): the waypoints lead out of the disc.
    LeaveKeepOut,
}

/// A robot's goal for this cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    pub kind: GoalKind,
    /// Goal cell (None for hold and failures).
    pub target: Option<CellIndex>,
    /// Waypoints (metres, map frame) from the robot's planning cell to the goal,
    /// shortcut; empty when there is nowhere to drive.
    pub waypoints_m: Vec<(f64, f64)>,
    /// Costmap-weighted path cost (metres), 0 when not moving.
    pub path_cost: f64,
}

impl Goal {
    fn idle(kind: GoalKind) -> Self {
        Self {
            kind,
            target: None,
            waypoints_m: Vec::new(),
            path_cost: 0.0,
        }
    }
}

/// Plans every robot's goal on `costmap` (see the module docs). `frontiers` come from
/// [`detect_frontiers`](super::frontier::detect_frontiers) on the same costmap.
pub fn plan_goals(
    costmap: &Costmap,
    frontiers: &[Frontier],
    robots: &[RobotState],
    options: &PlanOptions,
) -> Result<Vec<Goal>, ExploreError> {
    options.validate()?;
    let nav = costmap.nav();
    let mut goals: Vec<Option<Goal>> = vec![None; robots.len()];
    let mut starts = Vec::with_capacity(robots.len());
    // Per robot: the way out of a keep-out disc it stands in (empty when it does not).
    let mut escapes: Vec<Vec<CellIndex>> = Vec::with_capacity(robots.len());
    for r in robots {
        let cell = nav.cell_of(r.map_from_robot.x_m, r.map_from_robot.y_m);
        let escape = if costmap.in_keep_out(cell) {
            escape_path(costmap, cell, options.max_expansions)
        } else {
            None
        };
        match escape {
            Some(cells) => {
                starts.push(cells.last().copied().ok_or(PlanError::StartBlocked(cell)));
                escapes.push(cells);
            }
            None => {
                starts.push(
                    costmap
                        .nearest_traversable(cell, options.escape_radius_m)
                        .ok_or(PlanError::StartBlocked(cell)),
                );
                escapes.push(Vec::new());
            }
        }
    }
    // Point goals.
    for (i, r) in robots.iter().enumerate() {
        let (kind, point) = match r.mode {
            RobotMode::Explore => continue,
            RobotMode::Hold => {
                goals[i] = Some(Goal::idle(GoalKind::Hold));
                continue;
            }
            RobotMode::ReturnHome => (GoalKind::ReturnHome, r.home_m),
            RobotMode::GoTo { x_m, y_m } => (GoalKind::GoTo, (x_m, y_m)),
        };
        goals[i] = Some(match &starts[i] {
            Err(e) => Goal::idle(GoalKind::Failed(e.clone())),
            Ok(start) => point_goal(costmap, *start, point, kind, options),
        });
    }
    // Frontier task split among the exploring robots that have a start cell.
    let mut order: Vec<usize> = (0..frontiers.len()).collect();
    order.sort_by(|&a, &b| {
        frontiers[b]
            .gain_m2
            .total_cmp(&frontiers[a].gain_m2)
            .then(a.cmp(&b))
    });
    order.truncate(options.max_frontiers);
    let chosen: Vec<Frontier> = order.iter().map(|&j| frontiers[j].clone()).collect();
    let mut explorers = Vec::new();
    let mut fields: Vec<DistanceField> = Vec::new();
    for (i, r) in robots.iter().enumerate() {
        if r.mode != RobotMode::Explore {
            continue;
        }
        match &starts[i] {
            Err(e) => goals[i] = Some(Goal::idle(GoalKind::Failed(e.clone()))),
            Ok(start) => match distance_field(costmap, *start, options.max_expansions) {
                Ok(f) => {
                    explorers.push(i);
                    fields.push(f);
                }
                Err(e) => goals[i] = Some(Goal::idle(GoalKind::Failed(e))),
            },
        }
    }
    let field_refs: Vec<Option<&DistanceField>> = fields.iter().map(Some).collect();
    let bonus = |k: usize, j: usize| -> f64 {
        let Some(prev) = robots[explorers[k]].previous_goal_m else {
            return 0.0;
        };
        let (x, y) = nav.cell_center_m(chosen[j].representative);
        if (x - prev.0).hypot(y - prev.1) <= options.keep_goal_radius_m {
            -options.keep_goal_bonus
        } else {
            0.0
        }
    };
    let split = split_tasks(&field_refs, &chosen, &options.weights, bonus)?;
    let mut taken = vec![0usize; chosen.len()];
    for a in &split {
        if let Some(j) = a.column {
            taken[j] += 1;
        }
    }
    for (k, a) in split.iter().enumerate() {
        let i = explorers[k];
        goals[i] = Some(match a.column {
            None => Goal::idle(GoalKind::NoReachableFrontier),
            Some(j) => {
                let target = chosen[j].representative;
                let cells = fields[k].path_to(target).unwrap_or_default();
                Goal {
                    kind: GoalKind::Frontier {
                        index: order[j],
                        shared: taken[j] > 1,
                    },
                    target: Some(target),
                    waypoints_m: shortcut_path(costmap, &cells, options.shortcut_window),
                    path_cost: fields[k].cost(target).unwrap_or(0.0),
                }
            }
        });
    }
    Ok(goals
        .into_iter()
        .zip(&escapes)
        .map(|(g, escape)| {
            out_first(
                costmap,
                g.unwrap_or_else(|| Goal::idle(GoalKind::Hold)),
                escape,
            )
        })
        .collect())
}

/// A goal planned from the exit of a keep-out disc, with the way out in front of it (the
/// escape's cell centres up to the exit, where the planned waypoints start). A robot told
/// to hold stays; one with nowhere to drive gets the way out alone
/// ([`GoalKind::LeaveKeepOut`]).
fn out_first(costmap: &Costmap, mut goal: Goal, escape: &[CellIndex]) -> Goal {
    if escape.len() < 2 || goal.kind == GoalKind::Hold {
        return goal;
    }
    let nav = costmap.nav();
    if goal.waypoints_m.is_empty() {
        // Nowhere else to go: at least out of the disc.
        goal = Goal {
            kind: GoalKind::LeaveKeepOut,
            target: escape.last().copied(),
            waypoints_m: escape
                .last()
                .map(|&c| nav.cell_center_m(c))
                .into_iter()
                .collect(),
            path_cost: 0.0,
        };
    }
    let mut waypoints: Vec<(f64, f64)> = escape[..escape.len() - 1]
        .iter()
        .map(|&c| nav.cell_center_m(c))
        .collect();
    let escape_m: f64 = escape
        .windows(2)
        .map(|w| f64::from(w[1].x - w[0].x).hypot(f64::from(w[1].y - w[0].y)))
        .sum::<f64>()
        * nav.resolution_m();
    waypoints.append(&mut goal.waypoints_m);
    goal.waypoints_m = waypoints;
    goal.path_cost += escape_m;
    goal
}

fn point_goal(
    costmap: &Costmap,
    start: CellIndex,
    point_m: (f64, f64),
    kind: GoalKind,
    options: &PlanOptions,
) -> Goal {
    let nav = costmap.nav();
    let cell = nav.cell_of(point_m.0, point_m.1);
    let Some(goal) = costmap.nearest_traversable(cell, options.escape_radius_m) else {
        let err = if nav.index_of(cell).is_none() {
            PlanError::GoalOutside(cell)
        } else {
            PlanError::GoalBlocked(cell)
        };
        return Goal::idle(GoalKind::Failed(err));
    };
    match astar(costmap, start, goal, options.max_expansions) {
        Ok(p) => Goal {
            kind,
            target: Some(goal),
            waypoints_m: shortcut_path(costmap, &p.cells, options.shortcut_window),
            path_cost: p.cost,
        },
        Err(e) => Goal::idle(GoalKind::Failed(e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::costmap::CostmapOptions;
    use crate::explore::frontier::{FrontierOptions, detect_frontiers};
    use crate::explore::navgrid::{CellClass, NavGrid};

    /// A 4 m × 1 m corridor (0.1 m cells), walled, open (unknown) at the right end.
    fn corridor() -> Costmap {
        let mut nav = NavGrid::new(0.1, CellIndex::new(0, 0), 50, 12).unwrap();
        for i in 0..nav.len() {
            let c = nav.cell_at(i);
            let class = if c.y == 0 || c.y == 11 || c.x == 0 {
                CellClass::Occupied
            } else if c.x < 40 {
                CellClass::Free
            } else {
                CellClass::Unknown
            };
            nav.set(c, class);
        }
        let opts = CostmapOptions {
            robot_radius_m: 0.15,
            inflation_radius_m: 0.3,
            ..CostmapOptions::default()
        };
        Costmap::new(nav, &opts).unwrap()
    }

    fn robot(x: f64, mode: RobotMode) -> RobotState {
        RobotState {
            map_from_robot: Pose2::new(x, 0.6, 0.0),
            mode,
            home_m: (0.5, 0.6),
            previous_goal_m: None,
        }
    }

    #[test]
    fn modes_and_more_robots_than_frontiers() {
        let cm = corridor();
        let frontiers = detect_frontiers(&cm, &FrontierOptions::default()).unwrap();
        assert_eq!(frontiers.len(), 1);
        let robots = [
            robot(1.0, RobotMode::Explore),
            robot(2.0, RobotMode::Explore),
            robot(3.0, RobotMode::ReturnHome),
            robot(3.0, RobotMode::GoTo { x_m: 9.0, y_m: 0.6 }),
            robot(3.0, RobotMode::Hold),
        ];
        let goals = plan_goals(&cm, &frontiers, &robots, &PlanOptions::default()).unwrap();
        // Both explorers get the one frontier; the second one sent is marked shared.
        let shared: Vec<bool> = goals[..2]
            .iter()
            .map(|g| match g.kind {
                GoalKind::Frontier { index: 0, shared } => shared,
                ref other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(shared, vec![true, true]);
        let last = goals[1].waypoints_m.last().copied().unwrap();
        assert!((last.0 - 3.95).abs() < 1e-9, "{last:?}");
        assert_eq!(goals[2].kind, GoalKind::ReturnHome);
        let home = goals[2].waypoints_m.last().copied().unwrap();
        assert!(
            (home.0 - 0.55).abs() < 0.2 && (home.1 - 0.65).abs() < 0.2,
            "{home:?}"
        );
        assert!(matches!(
            goals[3].kind,
            GoalKind::Failed(PlanError::GoalOutside(_))
        ));
        assert_eq!(goals[4].kind, GoalKind::Hold);
        assert!(goals[4].waypoints_m.is_empty());
        // A robot alone (cut off from the master) still gets the frontier.
        let alone = plan_goals(&cm, &frontiers, &robots[..1], &PlanOptions::default()).unwrap();
        assert!(matches!(
            alone[0].kind,
            GoalKind::Frontier {
                index: 0,
                shared: false
            }
        ));
        // No frontier left: exploration is over.
        let done = plan_goals(&cm, &[], &robots[..1], &PlanOptions::default()).unwrap();
        assert_eq!(done[0].kind, GoalKind::NoReachableFrontier);
    }
}
