//! What the robot does on its own when the mission mode lets it drive: frontier
//! exploration on its own local map, going to a point, returning home (the local origin,
//! where the robot started).
//!
//! The pipeline is `meshslam_slam::explore` (docs/exploration.md): the local map rendered
//! at [`AutonomyOptions::map_resolution_m`] → classified grid → inflated costmap →
//! frontiers → goal (the task split with this robot alone; the master's assignment over
//! the mesh is not wired yet) → shortcut waypoints → pure pursuit. Planning is the
//! expensive part, so it runs at a bounded rate ([`AutonomyOptions::replan_period_ns`]),
//! and sooner only when the robot has arrived or is stuck; every tick in between is a
//! pure-pursuit step on the current path.
//!
//! A robot that makes no progress for [`AutonomyOptions::stuck_after_ns`] backs off for
//! [`AutonomyOptions::back_off_ns`] and plans again. Like the rest of the node it reads
//! no clock: `now_ns` comes from the caller.

use meshslam_slam::Pose2;
use meshslam_slam::explore::{
    ClassifyOptions, Costmap, CostmapOptions, FollowStatus, FrontierOptions, GoalKind, NavGrid,
    PathFollower, PlanOptions, PurePursuitOptions, RobotMode, RobotState, detect_frontiers,
    plan_goals,
};
use meshslam_wire::{Command, MissionCommand};

use super::mapping::Mapping;
use crate::drive::Motion;

/// Planner and controller parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct AutonomyOptions {
    /// Resolution the local map is rendered at for planning (coarser = cheaper).
    pub map_resolution_m: f64,
    /// Longest time between two plans while driving.
    pub replan_period_ns: u64,
    /// Shortest time between two plans (after an arrival, a failure or a finished
    /// exploration the planner is not rerun every tick).
    pub min_replan_gap_ns: u64,
    /// When exploration found nothing left, how often it looks again.
    pub idle_replan_ns: u64,
    /// No progress of `stuck_distance_m` for this long = stuck.
    pub stuck_after_ns: u64,
    pub stuck_distance_m: f64,
    /// How long a stuck robot backs off (at `back_off_mps`, negative = reverse).
    pub back_off_ns: u64,
    pub back_off_mps: f64,
    pub costmap: CostmapOptions,
    pub frontier: FrontierOptions,
    pub plan: PlanOptions,
    pub follow: PurePursuitOptions,
}

impl Default for AutonomyOptions {
    fn default() -> Self {
        Self {
            map_resolution_m: 0.1,
            replan_period_ns: 2_000_000_000,
            min_replan_gap_ns: 500_000_000,
            idle_replan_ns: 5_000_000_000,
            stuck_after_ns: 4_000_000_000,
            stuck_distance_m: 0.1,
            back_off_ns: 1_000_000_000,
            back_off_mps: -0.1,
            costmap: CostmapOptions {
                // Footprint (0.2 m) plus discretisation and tracking margin.
                robot_radius_m: 0.3,
                inflation_radius_m: 0.7,
                ..CostmapOptions::default()
            },
            frontier: FrontierOptions {
                min_cluster_cells: 4,
                sensor_range_m: 6.0,
                gain_rays: 0,
            },
            plan: PlanOptions {
                max_expansions: 400_000,
                ..PlanOptions::default()
            },
            follow: PurePursuitOptions {
                lookahead_m: 0.4,
                ..PurePursuitOptions::default()
            },
        }
    }
}

/// What the autonomy is doing (for status and reports).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AutonomyState {
    /// Not planned yet.
    #[default]
    Idle,
    Following,
    BackingOff,
    /// Exploring and no reachable frontier is left on the local map.
    Explored,
    /// Arrived at the go-to point or home.
    Arrived,
    /// The last plan failed (start or goal blocked, outside the map).
    Failed,
}

/// Counters for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AutonomyCounters {
    pub plans: u64,
    pub plan_failures: u64,
    pub stuck: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct Autonomy {
    options: AutonomyOptions,
    mode: RobotMode,
    /// The go-to point as commanded, in the global frame when a global map exists.
    goto_global_m: Option<(f64, f64)>,
    follower: Option<PathFollower>,
    previous_goal_m: Option<(f64, f64)>,
    state: AutonomyState,
    next_plan_ns: u64,
    last_plan_ns: Option<u64>,
    last_motion_ns: Option<u64>,
    progress_ref: Option<(u64, Pose2)>,
    back_off_until_ns: u64,
    counters: AutonomyCounters,
}

impl Default for Autonomy {
    fn default() -> Self {
        Self::new(AutonomyOptions::default())
    }
}

impl Autonomy {
    pub fn new(options: AutonomyOptions) -> Self {
        Self {
            options,
            mode: RobotMode::Explore,
            goto_global_m: None,
            follower: None,
            previous_goal_m: None,
            state: AutonomyState::Idle,
            next_plan_ns: 0,
            last_plan_ns: None,
            last_motion_ns: None,
            progress_ref: None,
            back_off_until_ns: 0,
            counters: AutonomyCounters::default(),
        }
    }

    pub fn state(&self) -> AutonomyState {
        self.state
    }

    pub fn counters(&self) -> AutonomyCounters {
        self.counters
    }

    /// The current path (local map frame), if any.
    pub fn path_m(&self) -> Option<&[(f64, f64)]> {
        self.follower.as_ref().map(PathFollower::path)
    }

    /// A command was applied (mission commands change the goal).
    pub fn on_command(&mut self, command: &Command) {
        let Command::Mission(m) = command else {
            return;
        };
        let mode = match *m {
            MissionCommand::Explore => RobotMode::Explore,
            MissionCommand::ReturnHome => RobotMode::ReturnHome,
            MissionCommand::GoTo { x_m, y_m } => {
                self.goto_global_m = Some((f64::from(x_m), f64::from(y_m)));
                // Resolved into the local frame at planning time.
                RobotMode::GoTo {
                    x_m: f64::from(x_m),
                    y_m: f64::from(y_m),
                }
            }
            // Pause / e-stop are the command state's business: the node does not ask
            // for autonomous motion then.
            _ => return,
        };
        if mode != self.mode {
            self.mode = mode;
            self.follower = None;
            self.previous_goal_m = None;
            self.state = AutonomyState::Idle;
            // Plan at the next call.
            self.next_plan_ns = 0;
            self.last_plan_ns = None;
        }
    }

    /// The wheel command for autonomous driving at `now_ns` on `mapping`'s local map.
    /// `global_from_local` (once a master merged this robot) resolves go-to points given
    /// in the global frame; without it they are taken as local coordinates.
    pub fn motion(
        &mut self,
        now_ns: u64,
        mapping: &Mapping,
        global_from_local: Option<Pose2>,
    ) -> Motion {
        let pose = mapping.local_from_robot();
        let dt_s = self
            .last_motion_ns
            .map_or(0.05, |t| now_ns.saturating_sub(t) as f64 * 1e-9)
            .clamp(1e-3, 0.5);
        self.last_motion_ns = Some(now_ns);
        if now_ns < self.back_off_until_ns {
            return Motion::Twist {
                v_mps: self.options.back_off_mps,
                omega_radps: 0.0,
            };
        }
        if self.state == AutonomyState::BackingOff {
            self.state = AutonomyState::Idle;
            self.next_plan_ns = now_ns;
        }
        if self.follower.is_some() && self.is_stuck(now_ns, &pose) {
            self.counters.stuck += 1;
            tracing::debug!(x_m = pose.x_m, y_m = pose.y_m, "no progress: backing off");
            self.follower = None;
            self.previous_goal_m = None;
            self.progress_ref = None;
            self.state = AutonomyState::BackingOff;
            self.back_off_until_ns = now_ns + self.options.back_off_ns;
            return Motion::Twist {
                v_mps: self.options.back_off_mps,
                omega_radps: 0.0,
            };
        }
        let gap_ok = self
            .last_plan_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= self.options.min_replan_gap_ns);
        let wants_plan = now_ns >= self.next_plan_ns || (self.follower.is_none() && gap_ok);
        let settled = matches!(
            self.state,
            AutonomyState::Arrived | AutonomyState::Explored | AutonomyState::Failed
        );
        if wants_plan && gap_ok && !(settled && now_ns < self.next_plan_ns) {
            self.plan(now_ns, mapping, &pose, global_from_local);
        }
        let Some(follower) = self.follower.as_mut() else {
            return Motion::Stop;
        };
        let c = follower.command(&pose, dt_s);
        if c.status == FollowStatus::Arrived {
            self.follower = None;
            self.progress_ref = None;
            match self.mode {
                RobotMode::Explore => self.state = AutonomyState::Idle,
                _ => {
                    self.state = AutonomyState::Arrived;
                    self.next_plan_ns = now_ns + self.options.idle_replan_ns;
                }
            }
            return Motion::Stop;
        }
        Motion::Twist {
            v_mps: c.linear_mps,
            omega_radps: c.angular_rps,
        }
    }

    fn is_stuck(&mut self, now_ns: u64, pose: &Pose2) -> bool {
        match self.progress_ref {
            Some((t, p)) => {
                let moved = (pose.x_m - p.x_m).hypot(pose.y_m - p.y_m);
                if moved >= self.options.stuck_distance_m {
                    self.progress_ref = Some((now_ns, *pose));
                    false
                } else {
                    now_ns.saturating_sub(t) >= self.options.stuck_after_ns
                }
            }
            None => {
                self.progress_ref = Some((now_ns, *pose));
                false
            }
        }
    }

    fn plan(
        &mut self,
        now_ns: u64,
        mapping: &Mapping,
        pose: &Pose2,
        global_from_local: Option<Pose2>,
    ) {
        self.counters.plans += 1;
        self.last_plan_ns = Some(now_ns);
        self.next_plan_ns = now_ns + self.options.replan_period_ns;
        let mode = match (self.mode, self.goto_global_m, global_from_local) {
            (RobotMode::GoTo { .. }, Some((x, y)), Some(g)) => {
                let (lx, ly) = g.inverse().transform_point(x, y);
                RobotMode::GoTo { x_m: lx, y_m: ly }
            }
            (m, _, _) => m,
        };
        let grid = mapping.render(self.options.map_resolution_m);
        let planned = NavGrid::from_occupancy(&grid, &ClassifyOptions::default())
            .and_then(|nav| Costmap::new(nav, &self.options.costmap))
            .and_then(|cm| {
                let frontiers = if mode == RobotMode::Explore {
                    detect_frontiers(&cm, &self.options.frontier)?
                } else {
                    Vec::new()
                };
                let me = RobotState {
                    map_from_robot: *pose,
                    mode,
                    home_m: (0.0, 0.0),
                    previous_goal_m: self.previous_goal_m,
                };
                let goals = plan_goals(&cm, &frontiers, &[me], &self.options.plan)?;
                let goal = goals.into_iter().next();
                let target_m = goal
                    .as_ref()
                    .and_then(|g| g.target)
                    .map(|c| cm.nav().cell_center_m(c));
                Ok(goal.map(|g| (g, target_m)))
            });
        let goal = match planned {
            Ok(Some(goal)) => goal,
            Ok(None) => return,
            Err(err) => {
                self.counters.plan_failures += 1;
                tracing::debug!(%err, "exploration planner failed");
                self.fail(now_ns);
                return;
            }
        };
        let (goal, target_m) = goal;
        match goal.kind {
            GoalKind::Frontier { .. } | GoalKind::ReturnHome | GoalKind::GoTo => {
                if goal.waypoints_m.is_empty() {
                    self.follower = None;
                    self.state = AutonomyState::Arrived;
                    self.next_plan_ns = now_ns + self.options.min_replan_gap_ns;
                    return;
                }
                self.previous_goal_m = target_m;
                let set = match self.follower.as_mut() {
                    Some(f) => f.set_path(goal.waypoints_m),
                    None => PathFollower::new(goal.waypoints_m, &self.options.follow)
                        .map(|f| self.follower = Some(f)),
                };
                if let Err(err) = set {
                    self.counters.plan_failures += 1;
                    tracing::debug!(%err, "planned path rejected by the follower");
                    self.fail(now_ns);
                    return;
                }
                self.state = AutonomyState::Following;
            }
            GoalKind::NoReachableFrontier => {
                self.follower = None;
                self.state = AutonomyState::Explored;
                self.next_plan_ns = now_ns + self.options.idle_replan_ns;
            }
            GoalKind::Hold => {
                self.follower = None;
                self.state = AutonomyState::Idle;
            }
            GoalKind::Failed(err) => {
                self.counters.plan_failures += 1;
                tracing::debug!(?err, "no plan for this robot");
                self.fail(now_ns);
            }
        }
    }

    fn fail(&mut self, now_ns: u64) {
        self.follower = None;
        self.state = AutonomyState::Failed;
        self.next_plan_ns = now_ns + self.options.min_replan_gap_ns.max(1_000_000_000);
    }
}
