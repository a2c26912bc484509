//! The master's frontier assignment: the origin paper's task split (Eqs. 2-7) over the
//! global map, for every robot it can place.
//!
//! While this node is master it runs one round every [`AssignmentOptions::period_ns`],
//! and sooner (at most every [`AssignmentOptions::min_gap_ns`]) when a robot reached its
//! goal or a newly placed robot has none: the merged map rendered at the autonomy's
//! resolution, classified and inflated with the autonomy's options, frontiers detected,
//! each robot's current pose put in the global frame (`global_from_local` of the held
//! summary × its last local pose estimate), and one call of
//! [`plan_goals`](meshslam_slam::explore::plan_goals) — the same Kuhn-Munkres split
//! (`explore::assign`) every robot runs alone, here with all of them. Each goal goes back
//! into its robot's LOCAL frame and out in one [`FrontierAssignment`] on
//! `map/assignment`.
//!
//! Robots the master hears but has not placed in the global frame yet (no inter-robot
//! constraint) are listed as `unplaced` and explore on their own; robots not exploring
//! (paused, going home, teleoperated) take no part. With fewer than two placed robots
//! there is nothing to coordinate and no round runs: everyone splits alone.

use std::collections::BTreeMap;

use meshslam_slam::Pose2;
use meshslam_slam::explore::{
    ClassifyOptions, Costmap, ExploreError, GoalKind, KeepOutDisc, NavGrid, RobotMode, RobotState,
    detect_frontiers, plan_goals,
};
use meshslam_slam::grid::OccupancyGrid;
use meshslam_slam::merge::MapMerger;
use meshslam_wire::{AssignedGoal, FrontierAssignment, MapVersion, RobotId};

use super::autonomy::AutonomyOptions;

/// How often the master re-plans the split.
#[derive(Debug, Clone, PartialEq)]
pub struct AssignmentOptions {
    /// Longest time between two rounds.
    pub period_ns: u64,
    /// Shortest time between two rounds (arrivals, new robots).
    pub min_gap_ns: u64,
    /// How long a robot may follow a round (told in the message): 3 periods.
    pub valid_for_ms: u32,
    /// A robot this close to its assigned goal (global frame) has arrived.
    pub arrived_radius_m: f64,
}

impl Default for AssignmentOptions {
    fn default() -> Self {
        Self {
            period_ns: 2_500_000_000,
            min_gap_ns: 500_000_000,
            valid_for_ms: 7_500,
            arrived_radius_m: 0.6,
        }
    }
}

/// A robot the master may assign: who, where its local frame sits (None = not placed),
/// its latest pose in its local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub robot: RobotId,
    pub global_from_local: Option<Pose2>,
    pub local_from_robot: Pose2,
}

/// Counters for status and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AssignmentCounters {
    pub rounds: u64,
    pub failures: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct Assigner {
    options: AssignmentOptions,
    round: u64,
    last_round_ns: Option<u64>,
    /// Each robot's goal of the last round (global frame).
    goals_global_m: BTreeMap<RobotId, (f64, f64)>,
    /// The rendered global map and the merge digest it shows.
    rendered: Option<([u8; 32], OccupancyGrid)>,
    counters: AssignmentCounters,
}

impl Assigner {
    pub fn new(options: AssignmentOptions) -> Self {
        Self {
            options,
            round: 0,
            last_round_ns: None,
            goals_global_m: BTreeMap::new(),
            rendered: None,
            counters: AssignmentCounters::default(),
        }
    }

    pub fn counters(&self) -> AssignmentCounters {
        self.counters
    }

    /// No longer master: the next term starts afresh (rounds keep counting up).
    pub fn stop(&mut self) {
        self.last_round_ns = None;
        self.goals_global_m.clear();
        self.rendered = None;
    }

    fn due(&self, now_ns: u64, placed: &[(RobotId, Pose2)]) -> bool {
        let Some(last) = self.last_round_ns else {
            return true;
        };
        let since = now_ns.saturating_sub(last);
        if since >= self.options.period_ns {
            return true;
        }
        since >= self.options.min_gap_ns
            && placed
                .iter()
                .any(|(r, p)| match self.goals_global_m.get(r) {
                    None => true,
                    Some(g) => (g.0 - p.x_m).hypot(g.1 - p.y_m) <= self.options.arrived_radius_m,
                })
    }

    /// One round when due: the assignment to publish (and to apply to this node's own
    /// autonomy), computed on `merger`'s main component, which `version` describes, with
    /// the danger zones as keep-out discs (`keep_out`, global frame).
    #[allow(clippy::too_many_arguments)]
    pub fn poll(
        &mut self,
        now_ns: u64,
        master: RobotId,
        merger: &MapMerger,
        version: MapVersion,
        candidates: &[Candidate],
        autonomy: &AutonomyOptions,
        keep_out: &[KeepOutDisc],
    ) -> Option<FrontierAssignment> {
        let mut placed: Vec<(RobotId, Pose2)> = Vec::new();
        let mut unplaced = Vec::new();
        for c in candidates {
            match c.global_from_local {
                Some(g) => placed.push((c.robot, g * c.local_from_robot)),
                None => unplaced.push(c.robot),
            }
        }
        placed.sort_by_key(|(r, _)| *r);
        unplaced.sort_unstable();
        unplaced.dedup();
        if placed.len() < 2 || !self.due(now_ns, &placed) {
            return None;
        }
        self.last_round_ns = Some(now_ns);
        self.round += 1;
        self.counters.rounds += 1;
        match self.split(version, &placed, merger, autonomy, keep_out) {
            Ok((frontiers, goals_global)) => {
                let mut a = FrontierAssignment {
                    version,
                    master,
                    round: self.round,
                    valid_for_ms: self.options.valid_for_ms,
                    frontiers: u32::try_from(frontiers).unwrap_or(u32::MAX),
                    goals: Vec::new(),
                    unreachable: Vec::new(),
                    unplaced,
                };
                self.goals_global_m.clear();
                for (robot, goal) in goals_global {
                    let Some((global_m, mut g)) = goal else {
                        a.unreachable.push(robot);
                        continue;
                    };
                    let Some(c) = candidates.iter().find(|c| c.robot == robot) else {
                        continue;
                    };
                    let Some(placement) = c.global_from_local else {
                        continue;
                    };
                    let (x_m, y_m) = placement.inverse().transform_point(global_m.0, global_m.1);
                    #[allow(clippy::cast_possible_truncation)]
                    {
                        g.x_m = x_m as f32;
                        g.y_m = y_m as f32;
                    }
                    self.goals_global_m.insert(robot, global_m);
                    a.goals.push(g);
                }
                Some(a)
            }
            Err(err) => {
                self.counters.failures += 1;
                tracing::debug!(%err, "frontier assignment round failed");
                None
            }
        }
    }

    /// The split on the global map: the number of frontiers and, per placed robot, its
    /// goal in the global frame with the goal's figures (position not yet filled in).
    #[allow(clippy::type_complexity)]
    fn split(
        &mut self,
        version: MapVersion,
        placed: &[(RobotId, Pose2)],
        merger: &MapMerger,
        autonomy: &AutonomyOptions,
        keep_out: &[KeepOutDisc],
    ) -> Result<(usize, Vec<(RobotId, Option<((f64, f64), AssignedGoal)>)>), ExploreError> {
        let digest = merger.version().digest;
        if self.rendered.as_ref().is_none_or(|(d, _)| *d != digest) {
            self.rendered = Some((digest, merger.render_main(autonomy.map_resolution_m)));
        }
        let Some((_, grid)) = self.rendered.as_ref() else {
            return Ok((0, Vec::new()));
        };
        tracing::trace!(
            version = version.version,
            robots = placed.len(),
            "assignment round"
        );
        let nav = NavGrid::from_occupancy(grid, &ClassifyOptions::default())?;
        let cm = Costmap::with_keep_out(nav, &autonomy.costmap, keep_out)?;
        let frontiers = detect_frontiers(&cm, &autonomy.frontier)?;
        let states: Vec<RobotState> = placed
            .iter()
            .map(|(r, p)| RobotState {
                map_from_robot: *p,
                mode: RobotMode::Explore,
                // Unused in exploration.
                home_m: (0.0, 0.0),
                previous_goal_m: self.goals_global_m.get(r).copied(),
            })
            .collect();
        let goals = plan_goals(&cm, &frontiers, &states, &autonomy.plan)?;
        let weights = &autonomy.plan.weights;
        let out = placed
            .iter()
            .zip(goals)
            .map(|((robot, _), goal)| {
                let assigned = match (goal.kind, goal.target) {
                    (GoalKind::Frontier { index, shared }, Some(target)) => {
                        let gain_m2 = frontiers.get(index).map_or(0.0, |f| f.gain_m2);
                        let cost = weights.cost(goal.path_cost, gain_m2);
                        #[allow(clippy::cast_possible_truncation)]
                        let g = AssignedGoal {
                            robot: *robot,
                            x_m: 0.0,
                            y_m: 0.0,
                            path_cost_m: goal.path_cost.max(0.0) as f32,
                            gain_m2: gain_m2.max(0.0) as f32,
                            cost: cost as f32,
                            shared,
                        };
                        Some((cm.nav().cell_center_m(target), g))
                    }
                    _ => None,
                };
                (*robot, assigned)
            })
            .collect();
        Ok((frontiers.len(), out))
    }
}
