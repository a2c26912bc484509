//! One planning cycle: each robot's goal and the waypoints to it, from the current map.
//! The master calls [`plan_goals`] with every robot it reaches; a robot cut off from the
//! master calls it with itself alone, which is the per-robot fallback (its best frontier by
//! the same cost). Robots in return-home or go-to-point mode are planned to their point and
//! take no part in the task split. A robot standing inside a keep-out disc of the costmap
//! is planned from the disc's nearest exit, its way out first ([`escape_path`]).
//!
//! Point tasks ([`plan_goals_with_tasks`], e.g. the operator's goals for any robot)
//! outrank frontiers: they are split first among the exploring robots
//! ([`split_point_tasks`]: the cheapest robot, the holder kept), and the robots that took
//! one are left out of the frontier split.

use super::assign::CostMatrix;
use super::assign::{TaskWeights, split_tasks};
use super::costmap::Costmap;
use super::frontier::Frontier;
use super::keep_out::escape_path;
use super::search::{DistanceField, PlanError, astar, distance_field};
use super::smooth::{DEFAULT_SHORTCUT_WINDOW, shortcut_path};
use super::task::{PointTask, TaskOutcome, split_point_tasks};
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
    /// Go to the point task with this index in the list given to
    /// [`plan_goals_with_tasks`].
    Task {
        index: usize,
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
    plan_goals_with_tasks(costmap, frontiers, robots, &[], options).map(|p| p.goals)
}

/// One planning cycle with point tasks: every robot's goal and what became of each task.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// One per robot, in the order given.
    pub goals: Vec<Goal>,
    /// One per task, in the order given.
    pub tasks: Vec<TaskOutcome>,
}

/// [`plan_goals`] with point tasks that outrank frontiers (see the module docs): each
/// task goes to one exploring robot (the one with the least path cost to the task's
/// nearest traversable cell within `escape_radius_m`; its holder while that one explores
/// and reaches it); a robot given a task gets [`GoalKind::Task`] and no frontier.
pub fn plan_goals_with_tasks(
    costmap: &Costmap,
    frontiers: &[Frontier],
    robots: &[RobotState],
    tasks: &[PointTask],
    options: &PlanOptions,
) -> Result<Plan, ExploreError> {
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
    // The largest gains first, among the frontiers some explorer can reach: the cut to
    // `max_frontiers` comes after the reachability check, or unreachable frontiers with
    // large gains (unknown space seen through a wall gap, outside the site) would push
    // every reachable one out and end the exploration early.
    let mut order: Vec<usize> = (0..frontiers.len())
        .filter(|&j| {
            fields
                .iter()
                .any(|f| f.cost(frontiers[j].representative).is_some())
        })
        .collect();
    order.sort_by(|&a, &b| {
        frontiers[b]
            .gain_m2
            .total_cmp(&frontiers[a].gain_m2)
            .then(a.cmp(&b))
    });
    order.truncate(options.max_frontiers);
    let chosen: Vec<Frontier> = order.iter().map(|&j| frontiers[j].clone()).collect();
    // Point tasks first: they outrank frontiers.
    let (outcomes, task_of) = split_tasks_first(costmap, tasks, &explorers, &fields, options)?;
    for (k, task) in task_of.iter().enumerate() {
        let Some(j) = *task else { continue };
        let TaskOutcome::Taken { robot, .. } = outcomes[j] else {
            continue;
        };
        let Some(target) = task_target(costmap, &tasks[j], options).ok() else {
            continue;
        };
        let cells = fields[k].path_to(target).unwrap_or_default();
        goals[robot] = Some(Goal {
            kind: GoalKind::Task { index: j },
            target: Some(target),
            waypoints_m: shortcut_path(costmap, &cells, options.shortcut_window),
            path_cost: fields[k].cost(target).unwrap_or(0.0),
        });
    }
    // The frontier split among the explorers left.
    let free: Vec<usize> = (0..explorers.len())
        .filter(|&k| task_of[k].is_none())
        .collect();
    let explorers: Vec<usize> = free.iter().map(|&k| explorers[k]).collect();
    let fields: Vec<&DistanceField> = free.iter().map(|&k| &fields[k]).collect();
    let field_refs: Vec<Option<&DistanceField>> = fields.iter().map(|f| Some(*f)).collect();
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
    let goals = goals
        .into_iter()
        .zip(&escapes)
        .map(|(g, escape)| {
            out_first(
                costmap,
                g.unwrap_or_else(|| Goal::idle(GoalKind::Hold)),
                escape,
            )
        })
        .collect();
    Ok(Plan {
        goals,
        tasks: outcomes,
    })
}

/// A task's goal cell: the nearest traversable cell to its point within
/// `escape_radius_m`.
fn task_target(
    costmap: &Costmap,
    task: &PointTask,
    options: &PlanOptions,
) -> Result<CellIndex, PlanError> {
    let nav = costmap.nav();
    let cell = nav.cell_of(task.point_m.0, task.point_m.1);
    costmap
        .nearest_traversable(cell, options.escape_radius_m)
        .ok_or_else(|| {
            if nav.index_of(cell).is_none() {
                PlanError::GoalOutside(cell)
            } else {
                PlanError::GoalBlocked(cell)
            }
        })
}

/// The point-task split among the explorers (indices into the robots, with their
/// distance fields): each task's outcome, and each explorer's task (by position in
/// `explorers`).
#[allow(clippy::type_complexity)]
fn split_tasks_first(
    costmap: &Costmap,
    tasks: &[PointTask],
    explorers: &[usize],
    fields: &[DistanceField],
    options: &PlanOptions,
) -> Result<(Vec<TaskOutcome>, Vec<Option<usize>>), ExploreError> {
    let mut task_of = vec![None; explorers.len()];
    if tasks.is_empty() {
        return Ok((Vec::new(), task_of));
    }
    let targets: Vec<Result<CellIndex, PlanError>> = tasks
        .iter()
        .map(|t| task_target(costmap, t, options))
        .collect();
    let mut costs = Vec::with_capacity(explorers.len() * tasks.len());
    for (k, &i) in explorers.iter().enumerate() {
        for (t, target) in tasks.iter().zip(&targets) {
            let cost = match target {
                Ok(cell) if !t.excluded.contains(&i) => fields[k].cost(*cell),
                _ => None,
            };
            costs.push(cost);
        }
    }
    let matrix = CostMatrix::new(explorers.len(), tasks.len(), costs)?;
    let holders: Vec<Option<usize>> = tasks
        .iter()
        .map(|t| {
            t.holder
                .and_then(|h| explorers.iter().position(|&i| i == h))
        })
        .collect();
    let rows = split_point_tasks(&matrix, &holders)?;
    let mut outcomes = Vec::with_capacity(tasks.len());
    for (j, (t, target)) in tasks.iter().zip(&targets).enumerate() {
        let allowed: Vec<usize> = (0..explorers.len())
            .filter(|&k| !t.excluded.contains(&explorers[k]))
            .collect();
        outcomes.push(match (rows[j], target) {
            (Some(k), _) => {
                task_of[k] = Some(j);
                TaskOutcome::Taken {
                    robot: explorers[k],
                    kept: holders[j] == Some(k),
                }
            }
            (None, _) if allowed.is_empty() => TaskOutcome::Waiting,
            (None, Err(e)) => TaskOutcome::Unreachable(Some(e.clone())),
            (None, Ok(_)) if allowed.iter().all(|&k| matrix.at(k, j).is_none()) => {
                TaskOutcome::Unreachable(None)
            }
            (None, Ok(_)) => TaskOutcome::Waiting,
        });
    }
    Ok((outcomes, task_of))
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
    use crate::explore::task::{PointTask, TaskOutcome};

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

    #[test]
    fn reachable_frontiers_are_not_cut_by_more_unreachable_ones_with_larger_gains() {
        // The corridor's open end (reachable, small gain), and more walled-off frontiers
        // than the split takes, each with a larger gain (unknown space behind a wall).
        let cm = corridor();
        let reachable = detect_frontiers(&cm, &FrontierOptions::default()).unwrap();
        assert_eq!(reachable.len(), 1);
        let options = PlanOptions::default();
        let mut frontiers: Vec<Frontier> = (0..options.max_frontiers + 5)
            .map(|k| Frontier {
                cells: vec![CellIndex::new(45, 20 + k as i32)],
                centroid_m: (4.55, 2.05 + 0.1 * k as f64),
                representative: CellIndex::new(45, 20 + k as i32),
                gain_m2: 100.0 + k as f64,
            })
            .collect();
        frontiers.push(Frontier {
            gain_m2: 0.5,
            ..reachable[0].clone()
        });
        let goals =
            plan_goals(&cm, &frontiers, &[robot(1.0, RobotMode::Explore)], &options).unwrap();
        assert_eq!(
            goals[0].kind,
            GoalKind::Frontier {
                index: frontiers.len() - 1,
                shared: false
            }
        );
    }

    #[test]
    fn a_point_task_goes_to_the_cheapest_explorer_and_the_rest_split_the_frontiers() {
        let cm = corridor();
        let frontiers = detect_frontiers(&cm, &FrontierOptions::default()).unwrap();
        let opts = PlanOptions::default();
        let robots = [
            robot(3.0, RobotMode::Explore),
            robot(1.0, RobotMode::Explore),
            robot(2.0, RobotMode::Explore),
            // Closest of all, but told to hold: takes no task.
            robot(0.6, RobotMode::Hold),
        ];
        let task = PointTask::at((0.5, 0.6));
        let plan =
            plan_goals_with_tasks(&cm, &frontiers, &robots, std::slice::from_ref(&task), &opts)
                .unwrap();
        // The robot at 1 m is the cheapest: it takes the task (a path to the left end)...
        assert_eq!(
            plan.tasks,
            vec![TaskOutcome::Taken {
                robot: 1,
                kept: false
            }]
        );
        assert_eq!(plan.goals[1].kind, GoalKind::Task { index: 0 });
        let end = plan.goals[1].waypoints_m.last().copied().unwrap();
        assert!(
            (end.0 - 0.5).abs() < 0.2 && (end.1 - 0.6).abs() < 0.2,
            "{end:?}"
        );
        assert!(
            (plan.goals[1].path_cost - 0.5).abs() < 0.2,
            "{:?}",
            plan.goals[1]
        );
        // ... and the two others split the frontiers (one frontier: both, shared).
        for g in [&plan.goals[0], &plan.goals[2]] {
            assert_eq!(
                g.kind,
                GoalKind::Frontier {
                    index: 0,
                    shared: true
                }
            );
        }
        assert_eq!(plan.goals[3].kind, GoalKind::Hold);
        // Without the task the robot at 1 m explores too (the task took it out).
        let goals = plan_goals(&cm, &frontiers, &robots, &opts).unwrap();
        assert!(matches!(goals[1].kind, GoalKind::Frontier { .. }));

        // Hysteresis: robot 0 (3 m) took it in an earlier cycle and keeps it.
        let held = PointTask {
            holder: Some(0),
            ..task.clone()
        };
        let plan =
            plan_goals_with_tasks(&cm, &frontiers, &robots, std::slice::from_ref(&held), &opts)
                .unwrap();
        assert_eq!(
            plan.tasks,
            vec![TaskOutcome::Taken {
                robot: 0,
                kept: true
            }]
        );
        assert!(matches!(plan.goals[1].kind, GoalKind::Frontier { .. }));
        // The holder stops exploring (told to hold here): the cheapest explorer takes it.
        let mut left = robots.clone();
        left[0].mode = RobotMode::Hold;
        let plan = plan_goals_with_tasks(&cm, &frontiers, &left, &[held], &opts).unwrap();
        assert_eq!(
            plan.tasks,
            vec![TaskOutcome::Taken {
                robot: 1,
                kept: false
            }]
        );
        // A robot that declined it is passed over.
        let declined = PointTask {
            excluded: vec![1],
            ..task.clone()
        };
        let plan = plan_goals_with_tasks(&cm, &frontiers, &robots, &[declined], &opts).unwrap();
        assert_eq!(
            plan.tasks,
            vec![TaskOutcome::Taken {
                robot: 2,
                kept: false
            }]
        );
        // Outside the map: unreachable, and everyone explores; nobody exploring: waiting.
        let outside = PointTask::at((20.0, 0.6));
        let plan = plan_goals_with_tasks(
            &cm,
            &frontiers,
            &robots,
            std::slice::from_ref(&outside),
            &opts,
        )
        .unwrap();
        assert!(matches!(
            plan.tasks[0],
            TaskOutcome::Unreachable(Some(PlanError::GoalOutside(_)))
        ));
        assert!(
            plan.goals[..3]
                .iter()
                .all(|g| matches!(g.kind, GoalKind::Frontier { .. }))
        );
        let plan = plan_goals_with_tasks(&cm, &frontiers, &robots[3..], &[task], &opts).unwrap();
        assert_eq!(plan.tasks, vec![TaskOutcome::Waiting]);
    }
}
