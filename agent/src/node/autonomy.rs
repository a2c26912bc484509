//! What the robot does on its own when the mission mode lets it drive: frontier
//! exploration on its own local map, going to a point (the operator's `GoTo`, or a goal
//! mark for this robot: [`Autonomy::go_to`]), returning home (the point the node gives
//! [`Autonomy::motion`]: the local origin, where the robot started, or the operator's
//! home or nearest dock mark, see [`super::marks`]).
//!
//! The pipeline is `meshslam_slam::explore` (docs/exploration.md): the local map rendered
//! at [`AutonomyOptions::map_resolution_m`] → classified grid → inflated costmap →
//! frontiers → goal → shortcut waypoints → pure pursuit. The goal comes from one of two
//! places ([`GoalSource`]): while a fresh [`FrontierAssignment`] of the current master
//! names this robot (the task split over the global map, [`super::assignment`]), the
//! robot plans its own path on its local map to the assigned point; otherwise (no master,
//! cut off, the assignment older than its validity or from another node, the point not
//! reachable on the local map, or already reached) it runs the task split with itself
//! alone on its local map. Planning is the expensive part, so it runs at a bounded rate
//! ([`AutonomyOptions::replan_period_ns`]), and sooner only when the robot has arrived, is
//! stuck or got a new assigned goal; every tick in between is a pure-pursuit step on the
//! current path.
//!
//! A frontier goal the robot reached while it stays a frontier (unknown the laser cannot
//! see from there: behind the robot's 180° field of view, or occluded) is passed over for
//! [`REACHED_FRONTIER_NS`]: otherwise the split picks it again at every plan and the
//! robot sits on it for good.
//!
//! A robot that makes no progress for [`AutonomyOptions::stuck_after_ns`] backs off for
//! [`AutonomyOptions::back_off_ns`] and plans again. Like the rest of the node it reads
//! no clock: `now_ns` comes from the caller.

use meshslam_slam::Pose2;
use meshslam_slam::explore::{
    ClassifyOptions, Costmap, CostmapOptions, FollowStatus, FrontierOptions, GoalKind, KeepOutDisc,
    NavGrid, PathFollower, PlanOptions, PurePursuitOptions, RobotMode, RobotState,
    detect_frontiers, path_enters, plan_goals,
};
use meshslam_slam::render::RenderCache;
use meshslam_wire::{Command, FrontierAssignment, MissionCommand, RobotId};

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
    /// Follow the current master's frontier assignment while it is fresh (false: always
    /// the split with this robot alone).
    pub master_assignment: bool,
    /// An assignment is followed at most this long after it arrived, whatever it claims.
    pub max_assignment_age_ns: u64,
    /// A new assigned goal farther than this from the current one makes the robot plan
    /// at once; one this close to a goal already reached or given up is not taken again.
    pub reassign_radius_m: f64,
    /// An assigned goal is followed only while a frontier cell of the local map lies
    /// this close to it.
    pub stale_radius_m: f64,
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
                // Lethal: the footprint (0.25 m) plus half a 0.1 m planning cell (a wall's
                // face may lie that far in front of its cell's centre). Narrower would
                // close 0.9 m doors seen a cell thick on each jamb.
                robot_radius_m: 0.3,
                // Clearance cost: a step costs 7× its length at the lethal edge, 3.7× at
                // 0.5 m, 1.7× at 0.7 m, 1× from 0.9 m, so paths keep to the middle of
                // doors and gaps and off walls where there is room, and a local map or
                // pose 0.1-0.2 m off (measured at the contacts) still leaves the body
                // clear (docs/benchmarks.md, "Wall contacts").
                inflation_radius_m: 0.9,
                wall_cost_weight: 6.0,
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
            master_assignment: true,
            max_assignment_age_ns: 7_500_000_000,
            reassign_radius_m: 0.5,
            stale_radius_m: 1.0,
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

/// Where the current goal came from (for status and reports).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GoalSource {
    /// No goal (idle, or not exploring).
    #[default]
    None,
    /// The task split with this robot alone on its local map (or a commanded point).
    SelfChosen,
    /// The current master's frontier assignment.
    MasterAssigned,
}

/// Counters for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AutonomyCounters {
    pub plans: u64,
    pub plan_failures: u64,
    pub stuck: u64,
    /// Assignments taken (from the current master, with a goal for this robot).
    pub assignments_in: u64,
    /// Plans to a master-assigned goal.
    pub assigned_plans: u64,
    /// Assigned goals this robot could not plan to on its local map (it fell back to its
    /// own split).
    pub assigned_unreachable: u64,
    /// Assigned goals that were no frontier on this robot's (fresher) local map any more.
    pub assigned_stale: u64,
    /// Time spent driving a path, by goal source.
    pub driving_assigned_ns: u64,
    pub driving_self_ns: u64,
}

/// The latest assignment that named this robot.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Assigned {
    received_ns: u64,
    valid_for_ns: u64,
    master: RobotId,
    round: u64,
    /// Local frame.
    goal_m: (f64, f64),
}

/// See the module docs.
#[derive(Debug)]
pub struct Autonomy {
    options: AutonomyOptions,
    mode: RobotMode,
    /// The go-to point in the global frame: as commanded (when a global map exists), or
    /// a global-frame goal mark. None: the mode's point is in the local frame.
    goto_global_m: Option<(f64, f64)>,
    /// Where returning home goes (local frame), as the node last said.
    home_m: (f64, f64),
    /// The home point the current plan was made with.
    planned_home_m: (f64, f64),
    follower: Option<PathFollower>,
    previous_goal_m: Option<(f64, f64)>,
    /// Frontier goals reached (local frame) and when: passed over for a while.
    reached_frontiers: std::collections::VecDeque<(u64, (f64, f64))>,
    /// The local map's finished part, kept between plans (every plan renders the map).
    render_cache: RenderCache,
    state: AutonomyState,
    next_plan_ns: u64,
    last_plan_ns: Option<u64>,
    last_motion_ns: Option<u64>,
    progress_ref: Option<(u64, Pose2)>,
    back_off_until_ns: u64,
    counters: AutonomyCounters,
    /// The master the election chose, as the node last said.
    master: Option<RobotId>,
    assigned: Option<Assigned>,
    /// (master, round) and goal (local frame) of the assignment last reached or given up.
    consumed: Option<(RobotId, u64, (f64, f64))>,
    source: GoalSource,
    /// The keep-out discs (local frame) the current plan was made with.
    planned_keep_out: Vec<KeepOutDisc>,
}

/// How long a frontier goal reached without clearing the frontier is passed over.
pub const REACHED_FRONTIER_NS: u64 = 60_000_000_000;

/// A frontier whose goal cell lies this close to a reached one is passed over.
const REACHED_FRONTIER_RADIUS_M: f64 = 0.5;

/// At most this many reached frontier goals are remembered (oldest dropped).
const MAX_REACHED_FRONTIERS: usize = 64;

/// Keep-out discs that moved or grew by more than this make the robot plan again at once.
const KEEP_OUT_REPLAN_M: f64 = 0.1;

/// A home point that moved by more than this while returning makes the robot plan again
/// at once.
const HOME_REPLAN_M: f64 = 0.1;

/// Whether two lists of keep-out discs differ enough to plan again.
fn keep_out_changed(a: &[KeepOutDisc], b: &[KeepOutDisc]) -> bool {
    a.len() != b.len()
        || a.iter().zip(b).any(|(p, q)| {
            (p.x_m - q.x_m).hypot(p.y_m - q.y_m) > KEEP_OUT_REPLAN_M
                || (p.radius_m - q.radius_m).abs() > KEEP_OUT_REPLAN_M
        })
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
            home_m: (0.0, 0.0),
            planned_home_m: (0.0, 0.0),
            follower: None,
            previous_goal_m: None,
            reached_frontiers: std::collections::VecDeque::new(),
            render_cache: RenderCache::default(),
            state: AutonomyState::Idle,
            next_plan_ns: 0,
            last_plan_ns: None,
            last_motion_ns: None,
            progress_ref: None,
            back_off_until_ns: 0,
            counters: AutonomyCounters::default(),
            master: None,
            assigned: None,
            consumed: None,
            source: GoalSource::None,
            planned_keep_out: Vec::new(),
        }
    }

    pub fn options(&self) -> &AutonomyOptions {
        &self.options
    }

    /// Where the current goal came from.
    pub fn goal_source(&self) -> GoalSource {
        self.source
    }

    /// The master the election chose (assignments of anyone else are ignored).
    pub fn set_master(&mut self, master: Option<RobotId>) {
        self.master = master;
    }

    /// An assignment arrived at `now_ns` (or this node, as master, computed it). Taken
    /// when it comes from the current master and names a frontier for robot `me`; a new
    /// goal makes the robot plan at once. (A goal mark handed to `me` is the node's
    /// business: it becomes a go-to, node::marks.)
    pub fn on_assignment(&mut self, now_ns: u64, me: RobotId, a: &FrontierAssignment) {
        if !self.options.master_assignment || self.master != Some(a.master) {
            return;
        }
        let Some(goal) = a.goal_of(me).filter(|g| g.is_frontier()) else {
            // Placed but nothing reachable for us, not placed, or a goal mark: our own
            // split while exploring.
            self.assigned = None;
            return;
        };
        self.counters.assignments_in += 1;
        let goal_m = (f64::from(goal.x_m), f64::from(goal.y_m));
        let moved = self.assigned.is_none_or(|p| {
            (p.goal_m.0 - goal_m.0).hypot(p.goal_m.1 - goal_m.1) > self.options.reassign_radius_m
        });
        self.assigned = Some(Assigned {
            received_ns: now_ns,
            valid_for_ns: (u64::from(a.valid_for_ms) * 1_000_000)
                .min(self.options.max_assignment_age_ns),
            master: a.master,
            round: a.round,
            goal_m,
        });
        if self.mode == RobotMode::Explore && (moved || self.source != GoalSource::MasterAssigned) {
            self.next_plan_ns = now_ns;
        }
    }

    /// The assigned goal to follow at `now_ns`, if any (see the module docs).
    fn fresh_assignment(&self, now_ns: u64) -> Option<Assigned> {
        let a = self.assigned?;
        let fresh = self.options.master_assignment
            && self.mode == RobotMode::Explore
            && self.master == Some(a.master)
            && now_ns.saturating_sub(a.received_ns) <= a.valid_for_ns
            && self.consumed.is_none_or(|(m, round, goal_m)| {
                (m, round) != (a.master, a.round)
                    && (goal_m.0 - a.goal_m.0).hypot(goal_m.1 - a.goal_m.1)
                        > self.options.reassign_radius_m
            });
        fresh.then_some(a)
    }

    /// The current assignment is done with (reached, unusable, or a trap).
    fn consume(&mut self) {
        self.consumed = self.assigned.map(|a| (a.master, a.round, a.goal_m));
    }

    pub fn state(&self) -> AutonomyState {
        self.state
    }

    pub fn counters(&self) -> AutonomyCounters {
        self.counters
    }

    /// The keep-out discs (local frame, the operator's danger zones) of the latest plan.
    pub fn keep_out(&self) -> &[KeepOutDisc] {
        &self.planned_keep_out
    }

    /// The current path (local map frame), if any.
    pub fn path_m(&self) -> Option<&[(f64, f64)]> {
        self.follower.as_ref().map(PathFollower::path)
    }

    /// What the robot was told to do (explore, go to a point, return home).
    pub fn mode(&self) -> RobotMode {
        self.mode
    }

    /// Goes to a point as a commanded go-to does (same mode, path and arrival): `local_m`
    /// in the local frame; `global_m` the same point in the global frame when it was given
    /// there (then placed again through `global_from_local` at every plan).
    pub fn go_to(&mut self, local_m: (f64, f64), global_m: Option<(f64, f64)>) {
        self.goto_global_m = global_m;
        self.set_mode(RobotMode::GoTo {
            x_m: local_m.0,
            y_m: local_m.1,
        });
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
        self.set_mode(mode);
    }

    /// A new mode starts from scratch (planned at the next call); the same one goes on.
    fn set_mode(&mut self, mode: RobotMode) {
        if mode != self.mode {
            self.mode = mode;
            self.source = GoalSource::None;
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
    /// in the global frame; without it they are taken as local coordinates. No path or
    /// frontier goal enters a `keep_out` disc (local frame; the operator's danger zones);
    /// when they change and the robot stands in one or its path enters one, it plans
    /// again at once. Returning home goes to `home_m` (local frame); when it moves by more
    /// than 0.1 m while returning, the robot plans again at once.
    pub fn motion(
        &mut self,
        now_ns: u64,
        mapping: &Mapping,
        global_from_local: Option<Pose2>,
        keep_out: &[KeepOutDisc],
        home_m: (f64, f64),
    ) -> Motion {
        let pose = mapping.local_from_robot();
        let elapsed_ns = self.last_motion_ns.map_or(0, |t| now_ns.saturating_sub(t));
        let dt_s = self
            .last_motion_ns
            .map_or(0.05, |t| now_ns.saturating_sub(t) as f64 * 1e-9)
            .clamp(1e-3, 0.5);
        self.last_motion_ns = Some(now_ns);
        if self.follower.is_some() {
            match self.source {
                GoalSource::MasterAssigned => self.counters.driving_assigned_ns += elapsed_ns,
                GoalSource::SelfChosen => self.counters.driving_self_ns += elapsed_ns,
                GoalSource::None => {}
            }
        }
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
            if self.source == GoalSource::MasterAssigned {
                // Do not drive into the same trap again: own split until another goal.
                self.consume();
            }
            self.source = GoalSource::None;
            self.state = AutonomyState::BackingOff;
            self.back_off_until_ns = now_ns + self.options.back_off_ns;
            return Motion::Twist {
                v_mps: self.options.back_off_mps,
                omega_radps: 0.0,
            };
        }
        self.home_m = home_m;
        if self.mode == RobotMode::ReturnHome
            && (home_m.0 - self.planned_home_m.0).hypot(home_m.1 - self.planned_home_m.1)
                > HOME_REPLAN_M
        {
            // Another home or dock: plan for it at once (also when arrived at the old one).
            self.next_plan_ns = self.next_plan_ns.min(now_ns);
            if matches!(
                self.state,
                AutonomyState::Arrived | AutonomyState::Explored | AutonomyState::Failed
            ) {
                self.state = AutonomyState::Idle;
            }
        }
        if keep_out_changed(keep_out, &self.planned_keep_out) {
            // New or moved zones: plan at once when the robot stands in one or its path
            // enters one; otherwise they count from the next regular plan.
            let margin_m = self.options.costmap.robot_radius_m;
            let here = [(pose.x_m, pose.y_m)];
            let affected = path_enters(&here, keep_out, margin_m)
                || self
                    .follower
                    .as_ref()
                    .is_some_and(|f| path_enters(f.path(), keep_out, margin_m));
            if affected {
                self.next_plan_ns = self.next_plan_ns.min(now_ns);
                if matches!(
                    self.state,
                    AutonomyState::Arrived | AutonomyState::Explored | AutonomyState::Failed
                ) {
                    self.state = AutonomyState::Idle;
                }
            }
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
            self.plan(now_ns, mapping, &pose, global_from_local, keep_out);
        }
        let Some(follower) = self.follower.as_mut() else {
            return Motion::Stop;
        };
        let c = follower.command(&pose, dt_s);
        if c.status == FollowStatus::Arrived {
            self.follower = None;
            self.progress_ref = None;
            if self.mode == RobotMode::Explore
                && let Some(goal) = self.previous_goal_m.take()
            {
                if self.reached_frontiers.len() >= MAX_REACHED_FRONTIERS {
                    self.reached_frontiers.pop_front();
                }
                self.reached_frontiers.push_back((now_ns, goal));
            }
            if self.source == GoalSource::MasterAssigned {
                self.consume();
            }
            self.source = GoalSource::None;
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
        keep_out: &[KeepOutDisc],
    ) {
        self.counters.plans += 1;
        self.planned_keep_out = keep_out.to_vec();
        self.planned_home_m = self.home_m;
        self.last_plan_ns = Some(now_ns);
        self.next_plan_ns = now_ns + self.options.replan_period_ns;
        let mode = match (self.mode, self.goto_global_m, global_from_local) {
            (RobotMode::GoTo { .. }, Some((x, y)), Some(g)) => {
                let (lx, ly) = g.inverse().transform_point(x, y);
                RobotMode::GoTo { x_m: lx, y_m: ly }
            }
            (m, _, _) => m,
        };
        let grid = mapping.render_cached(&mut self.render_cache, self.options.map_resolution_m);
        let assigned = if mode == RobotMode::Explore {
            self.fresh_assignment(now_ns)
        } else {
            None
        };
        let previous_goal_m = self.previous_goal_m;
        while self
            .reached_frontiers
            .front()
            .is_some_and(|(t, _)| now_ns.saturating_sub(*t) > REACHED_FRONTIER_NS)
        {
            self.reached_frontiers.pop_front();
        }
        let reached = &self.reached_frontiers;
        let home_m = self.home_m;
        let options = &self.options;
        // Some(still a frontier here) when the assigned goal could not be used.
        let mut assigned_unusable: Option<bool> = None;
        let planned = NavGrid::from_occupancy(&grid, &ClassifyOptions::default())
            .and_then(|nav| Costmap::with_keep_out(nav, &options.costmap, keep_out))
            .and_then(|cm| {
                let me = |mode| RobotState {
                    map_from_robot: *pose,
                    mode,
                    home_m,
                    previous_goal_m,
                };
                let target_of =
                    |g: &meshslam_slam::explore::Goal| g.target.map(|c| cm.nav().cell_center_m(c));
                let mut frontiers = if mode == RobotMode::Explore {
                    detect_frontiers(&cm, &options.frontier)?
                } else {
                    Vec::new()
                };
                frontiers.retain(|f| {
                    let (x, y) = f.representative_m(cm.nav());
                    !reached
                        .iter()
                        .any(|(_, p)| (p.0 - x).hypot(p.1 - y) <= REACHED_FRONTIER_RADIUS_M)
                });
                if let Some(a) = assigned {
                    // The master chose the frontier on a global map that lags our own:
                    // taken only while it is still a frontier here. The path is ours.
                    let r2 = options.stale_radius_m * options.stale_radius_m;
                    let live = frontiers.iter().any(|f| {
                        f.cells.iter().any(|c| {
                            let (x, y) = cm.nav().cell_center_m(*c);
                            (x - a.goal_m.0).powi(2) + (y - a.goal_m.1).powi(2) <= r2
                        })
                    });
                    let to = RobotMode::GoTo {
                        x_m: a.goal_m.0,
                        y_m: a.goal_m.1,
                    };
                    let goals = if live {
                        plan_goals(&cm, &[], &[me(to)], &options.plan)?
                    } else {
                        Vec::new()
                    };
                    match goals.into_iter().next() {
                        Some(g) if g.kind == GoalKind::GoTo && !g.waypoints_m.is_empty() => {
                            let target_m = target_of(&g);
                            return Ok(Some((g, target_m, GoalSource::MasterAssigned)));
                        }
                        _ => assigned_unusable = Some(live),
                    }
                }
                let goals = plan_goals(&cm, &frontiers, &[me(mode)], &options.plan)?;
                Ok(goals.into_iter().next().map(|g| {
                    let target_m = target_of(&g);
                    (g, target_m, GoalSource::SelfChosen)
                }))
            });
        if let Some(live) = assigned_unusable {
            // Explored already, not reachable on our map (yet), or reached: our own split
            // until the master sends another goal.
            if live {
                self.counters.assigned_unreachable += 1;
            } else {
                self.counters.assigned_stale += 1;
            }
            self.consume();
            tracing::debug!(live, "assigned goal not usable on the local map; own split");
        }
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
        let (goal, target_m, source) = goal;
        self.source = source;
        if source == GoalSource::MasterAssigned {
            self.counters.assigned_plans += 1;
        }
        match goal.kind {
            GoalKind::Frontier { .. }
            | GoalKind::Task { .. }
            | GoalKind::ReturnHome
            | GoalKind::GoTo
            | GoalKind::LeaveKeepOut => {
                if goal.waypoints_m.is_empty() {
                    self.source = GoalSource::None;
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
                self.source = GoalSource::None;
                self.follower = None;
                self.state = AutonomyState::Explored;
                self.next_plan_ns = now_ns + self.options.idle_replan_ns;
            }
            GoalKind::Hold => {
                self.source = GoalSource::None;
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
        self.source = GoalSource::None;
        self.follower = None;
        self.state = AutonomyState::Failed;
        self.next_plan_ns = now_ns + self.options.min_replan_gap_ns.max(1_000_000_000);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::SensorDriver;
    use crate::drive::synthetic::{SyntheticDrive, SyntheticParams};
    use meshslam_slam::options::SlamOptions;

    const STEP_NS: u64 = 100_000_000;

    /// A robot on the synthetic drive (room with a pillar) whose map is frozen after its
    /// first seconds: scans are fed while it stands still, then only odometry. A frontier
    /// goal it reaches therefore stays a frontier, as one behind a 180° laser does.
    struct Frozen {
        drive: SyntheticDrive,
        mapping: Mapping,
        autonomy: Autonomy,
        now_ns: u64,
    }

    impl Frozen {
        fn new() -> Self {
            let mut f = Self {
                drive: SyntheticDrive::new(&SyntheticParams {
                    seed: 3,
                    robot_id: 1,
                    room_width_m: 12.0,
                    room_height_m: 9.0,
                }),
                mapping: Mapping::new(SlamOptions::default(), 3),
                autonomy: Autonomy::new(AutonomyOptions {
                    master_assignment: false,
                    ..AutonomyOptions::default()
                }),
                now_ns: 0,
            };
            for _ in 0..60 {
                f.sense(Motion::Stop, true);
            }
            assert!(f.mapping.scans() > 0);
            f
        }

        fn sense(&mut self, motion: Motion, scan: bool) {
            self.now_ns += STEP_NS;
            self.drive.step(self.now_ns, motion).unwrap();
            if let Some(o) = self.drive.odometry() {
                self.mapping.add_odometry(&o.odometry);
            }
            let s = self.drive.take_scan().unwrap();
            if let (true, Some(s)) = (scan, s) {
                self.mapping.add_scan(&s);
            }
        }

        /// One autonomy step on the frozen map; the goal of the path followed after it.
        fn step(&mut self) -> Option<(f64, f64)> {
            let motion = self
                .autonomy
                .motion(self.now_ns, &self.mapping, None, &[], (0.0, 0.0));
            self.sense(motion, false);
            self.autonomy.path_m().and_then(|p| p.last().copied())
        }
    }

    /// A frontier goal the robot reached is passed over for `REACHED_FRONTIER_NS`: the
    /// robot drives on to another frontier instead of planning to where it stands again
    /// and again (without the skip the split picks the reached frontier every time: it
    /// was the best before and the robot only came closer). Fails if the skip is removed.
    #[test]
    fn a_reached_frontier_goal_is_passed_over_for_a_minute() {
        let mut f = Frozen::new();
        let mut reached: Option<(u64, (f64, f64))> = None;
        let mut last_goal = None;
        let mut moved_on_to = None;
        for _ in 0..600 {
            let goal = f.step();
            if goal.is_some() {
                last_goal = goal;
            }
            if reached.is_none()
                && goal.is_none()
                && f.autonomy.state() == AutonomyState::Idle
                && let Some(g) = last_goal
            {
                reached = Some((f.now_ns, g));
            }
            if let (Some((t, g)), Some(now)) = (reached, goal) {
                let d = (now.0 - g.0).hypot(now.1 - g.1);
                assert!(
                    f.now_ns - t > REACHED_FRONTIER_NS || d > REACHED_FRONTIER_RADIUS_M,
                    "planned to the reached frontier {g:?} again after {} s ({now:?})",
                    (f.now_ns - t) as f64 * 1e-9
                );
                moved_on_to.get_or_insert(now);
            }
        }
        let (_, g) = reached.expect("the robot reached a frontier goal");
        let next = moved_on_to.expect("the robot drove on to another frontier");
        assert!(
            f.autonomy.counters().plans >= 2 && (next.0 - g.0).hypot(next.1 - g.1) > 0.5,
            "{next:?} after {g:?}"
        );
    }
}
