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
//! `map/assignment`. With the frontier split off ([`AssignmentOptions::frontiers`],
//! `autonomy.master_assignment = false`, the default) the rounds hand out only the goal
//! marks below, and run only while there are some.
//!
//! Robots the master hears but has not placed in the global frame yet (no inter-robot
//! constraint) are listed as `unplaced` and explore on their own; robots not exploring
//! (paused, going home, teleoperated) take no part. With fewer than two placed robots
//! and no goal mark for any robot there is nothing to coordinate and no round runs:
//! everyone splits alone.
//!
//! The operator's goal marks for no robot in particular ("any robot") are point tasks
//! that outrank frontiers ([`plan_goals_with_tasks`]): each live one goes to exactly one
//! placed, exploring robot, the one with the least path cost to it on this map, as an
//! [`AssignedGoal`] with `mark` set (its point the mark's, in the robot's local frame);
//! that robot goes there and holds it (node::marks), and the frontiers are split among
//! the rest. Once taken a mark stays with its taker (hysteresis, [`MarkHold`]) while the
//! taker is alive, placed and exploring or going to it (status `Exploring`, or `GoingTo`
//! with the status's `goal_mark` that mark; a taker going there takes no part in the
//! frontier split, and its goal is planned as a go-to to the mark); it is passed on when
//! the taker leaves (paused, teleoperated, e-stopped, gone, unplaced), when it goes
//! somewhere else (`GoingTo` another point: an operator's go-to, or its own goal mark),
//! and when it is still `Exploring` [`AssignmentOptions::take_grace_ns`] after it was
//! handed the mark (it did not go); a robot that went elsewhere or did not go is passed
//! over for the mark until the mark moves. A mark nobody can reach on the map stays held, with a
//! WARN once (again after it moved or was reached); one that no robot is free for waits.
//! A new master starts from the takers of the last assignment it followed.

use std::collections::{BTreeMap, BTreeSet};

use meshslam_slam::Pose2;
use meshslam_slam::explore::{
    ClassifyOptions, Costmap, ExploreError, GoalKind, KeepOutDisc, NavGrid, PointTask, RobotMode,
    RobotState, TaskOutcome, detect_frontiers, plan_goals_with_tasks,
};
use meshslam_slam::grid::OccupancyGrid;
use meshslam_slam::merge::MapMerger;
use meshslam_wire::{AssignedGoal, FrontierAssignment, MapVersion, Mode, RobotId};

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
    /// A robot handed a goal mark and still exploring this long after is taken to have
    /// declined it (it did not go), and the mark is passed on.
    pub take_grace_ns: u64,
    /// Split the frontiers too (`autonomy.master_assignment`). False: rounds hand out
    /// only the goal marks for any robot (and run only while there are some); the other
    /// robots explore on their own.
    pub frontiers: bool,
}

impl Default for AssignmentOptions {
    fn default() -> Self {
        Self {
            period_ns: 2_500_000_000,
            min_gap_ns: 500_000_000,
            valid_for_ms: 7_500,
            arrived_radius_m: 0.6,
            take_grace_ns: 7_500_000_000,
            frontiers: true,
        }
    }
}

/// A robot the master may assign: who, where its local frame sits (None = not placed),
/// its latest pose in its local frame, its mode (`Exploring`, or `GoingTo`: taken into
/// account only as the taker of a goal mark) and the goal mark it reports going to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub robot: RobotId,
    pub global_from_local: Option<Pose2>,
    pub local_from_robot: Pose2,
    pub mode: Mode,
    /// Status `goal_mark`: the goal mark the robot is going to or holding.
    pub goal_mark: Option<u32>,
}

/// A goal mark for no robot in particular, as the master places it (global frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnyGoal {
    pub id: u32,
    pub global_m: (f64, f64),
}

/// Who holds a goal mark, since when (this node's clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MarkHold {
    pub robot: RobotId,
    pub handed_ns: u64,
}

/// Counters for status and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AssignmentCounters {
    pub rounds: u64,
    pub failures: u64,
    /// Goal marks handed to a (new) taker.
    pub marks_handed: u64,
    /// Goal marks passed on because their taker left the split or did not go.
    pub marks_released: u64,
    /// Goal marks found unreachable (one WARN each).
    pub marks_unreachable: u64,
}

/// A mark that moved farther than this is a new instruction (declines and warnings
/// forgotten).
const MARK_MOVED_M: f64 = 0.1;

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
    /// Who holds each goal mark (this term).
    holds: BTreeMap<u32, MarkHold>,
    /// Robots that did not go to a mark they were handed, with the mark's point then.
    declined: BTreeMap<u32, ((f64, f64), BTreeSet<RobotId>)>,
    /// Marks found unreachable (warned once), with the point then.
    warned: BTreeMap<u32, (f64, f64)>,
    /// The goal marks of the last round (to plan sooner when they change).
    last_marks: Vec<AnyGoal>,
    /// The takers in the last assignment of another master (a new term starts from them).
    observed: BTreeMap<u32, RobotId>,
}

fn moved(a: (f64, f64), b: (f64, f64)) -> bool {
    (a.0 - b.0).hypot(a.1 - b.1) > MARK_MOVED_M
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
            holds: BTreeMap::new(),
            declined: BTreeMap::new(),
            warned: BTreeMap::new(),
            last_marks: Vec::new(),
            observed: BTreeMap::new(),
        }
    }

    /// Who holds each goal mark for any robot (this term).
    pub fn holds(&self) -> &BTreeMap<u32, MarkHold> {
        &self.holds
    }

    /// An assignment of another master arrived (followed by this node): its takers of goal
    /// marks are where a term of this node would start from.
    pub fn observe(&mut self, a: &FrontierAssignment) {
        self.observed = a.mark_takers().collect();
    }

    pub fn counters(&self) -> AssignmentCounters {
        self.counters
    }

    /// No longer master: the next term starts afresh (rounds keep counting up).
    pub fn stop(&mut self) {
        self.last_round_ns = None;
        self.goals_global_m.clear();
        self.rendered = None;
        self.holds.clear();
        self.declined.clear();
        self.warned.clear();
        self.last_marks.clear();
    }

    /// `explorers`: the placed robots in the frontier split (not holding a mark).
    fn due(&self, now_ns: u64, explorers: &[(RobotId, Pose2)], marks: &[AnyGoal]) -> bool {
        let Some(last) = self.last_round_ns else {
            return true;
        };
        let since = now_ns.saturating_sub(last);
        if since >= self.options.period_ns {
            return true;
        }
        let marks_changed = marks.len() != self.last_marks.len()
            || marks
                .iter()
                .zip(&self.last_marks)
                .any(|(a, b)| a.id != b.id || moved(a.global_m, b.global_m));
        since >= self.options.min_gap_ns
            && (marks_changed
                || self.options.frontiers
                    && explorers
                        .iter()
                        .any(|(r, p)| match self.goals_global_m.get(r) {
                            None => true,
                            Some(g) => {
                                (g.0 - p.x_m).hypot(g.1 - p.y_m) <= self.options.arrived_radius_m
                            }
                        }))
    }

    /// Drops what no longer holds (every poll): holds, declines and warnings of marks
    /// gone (declines and warnings of marks moved too), and holds whose taker left the
    /// split or did not go (see the module docs).
    fn update_holds(&mut self, now_ns: u64, candidates: &[Candidate], marks: &[AnyGoal]) {
        if self.last_round_ns.is_none() && self.holds.is_empty() {
            // A new term: start from the takers the previous master named.
            for (&id, &robot) in &self.observed {
                self.holds.insert(
                    id,
                    MarkHold {
                        robot,
                        handed_ns: now_ns,
                    },
                );
            }
        }
        let at = |id: u32| marks.iter().find(|m| m.id == id).map(|m| m.global_m);
        self.declined
            .retain(|id, (p, _)| at(*id).is_some_and(|q| !moved(*p, q)));
        self.warned
            .retain(|id, p| at(*id).is_some_and(|q| !moved(*p, q)));
        let grace_ns = self.options.take_grace_ns;
        let mut released = Vec::new();
        for (&id, hold) in &self.holds {
            let Some(point) = at(id) else {
                released.push((id, None, "the mark is gone"));
                continue;
            };
            let taker = candidates
                .iter()
                .find(|c| c.robot == hold.robot && c.global_from_local.is_some());
            match taker.map(|c| (c.mode, c.goal_mark)) {
                Some((Mode::GoingTo, Some(going))) if going == id => {}
                Some((Mode::GoingTo, _)) => {
                    released.push((id, Some((point, hold.robot)), "the taker went elsewhere"));
                }
                Some((Mode::Exploring, _)) if now_ns.saturating_sub(hold.handed_ns) <= grace_ns => {
                }
                Some((Mode::Exploring, _)) => {
                    released.push((id, Some((point, hold.robot)), "the taker did not go"));
                }
                _ => released.push((id, None, "the taker left the split")),
            }
        }
        for (id, declined, why) in released {
            if let Some(hold) = self.holds.remove(&id) {
                tracing::debug!(id, robot = %hold.robot, why, "goal mark passed on");
                if at(id).is_some() {
                    self.counters.marks_released += 1;
                }
            }
            if let Some((point, robot)) = declined {
                self.declined
                    .entry(id)
                    .or_insert_with(|| (point, BTreeSet::new()))
                    .1
                    .insert(robot);
            }
        }
    }

    /// One round when due: the assignment to publish (and to apply to this node's own
    /// autonomy), computed on `merger`'s main component, which `version` describes, with
    /// the danger zones as keep-out discs (`keep_out`, global frame) and the goal marks
    /// for any robot (`marks`, global frame, sorted by id) as tasks.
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
        marks: &[AnyGoal],
    ) -> Option<FrontierAssignment> {
        self.update_holds(now_ns, candidates, marks);
        // Robots going somewhere take part only as the taker of a mark.
        let holding: BTreeSet<RobotId> = self.holds.values().map(|h| h.robot).collect();
        let candidates: Vec<Candidate> = candidates
            .iter()
            .filter(|c| {
                c.mode == Mode::Exploring || (c.mode == Mode::GoingTo && holding.contains(&c.robot))
            })
            .copied()
            .collect();
        let mut placed: Vec<(RobotId, Pose2, Mode)> = Vec::new();
        let mut unplaced = Vec::new();
        for c in &candidates {
            match c.global_from_local {
                Some(g) => placed.push((c.robot, g * c.local_from_robot, c.mode)),
                None => unplaced.push(c.robot),
            }
        }
        placed.sort_by_key(|(r, _, _)| *r);
        placed.dedup_by_key(|(r, _, _)| *r);
        unplaced.sort_unstable();
        unplaced.dedup();
        let explorers: Vec<(RobotId, Pose2)> = placed
            .iter()
            .filter(|(r, _, m)| *m == Mode::Exploring && !holding.contains(r))
            .map(|(r, p, _)| (*r, *p))
            .collect();
        let wanted = (self.options.frontiers && placed.len() >= 2)
            || (!marks.is_empty() && !placed.is_empty());
        if !wanted || !self.due(now_ns, &explorers, marks) {
            return None;
        }
        self.last_marks = marks.to_vec();
        self.last_round_ns = Some(now_ns);
        self.round += 1;
        self.counters.rounds += 1;
        match self.split(now_ns, version, &placed, merger, autonomy, keep_out, marks) {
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
                        if self.options.frontiers {
                            a.unreachable.push(robot);
                        }
                        continue;
                    };
                    let is_frontier = g.is_frontier();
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
                    if is_frontier {
                        self.goals_global_m.insert(robot, global_m);
                    }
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
    /// goal in the global frame with the goal's figures (position not yet filled in):
    /// a frontier's goal cell, or a mark's own point.
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    fn split(
        &mut self,
        now_ns: u64,
        version: MapVersion,
        placed: &[(RobotId, Pose2, Mode)],
        merger: &MapMerger,
        autonomy: &AutonomyOptions,
        keep_out: &[KeepOutDisc],
        marks: &[AnyGoal],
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
        let frontiers = if self.options.frontiers {
            detect_frontiers(&cm, &autonomy.frontier)?
        } else {
            Vec::new()
        };
        // A taker going to its mark is planned as a go-to there (no frontier for it); the
        // other marks are tasks for the exploring robots, their holders kept.
        let going_to = |robot: RobotId| -> Option<&AnyGoal> {
            let id = self
                .holds
                .iter()
                .find(|(_, h)| h.robot == robot)
                .map(|(id, _)| *id)?;
            marks.iter().find(|m| m.id == id)
        };
        let mut mark_of_robot: Vec<Option<u32>> = Vec::with_capacity(placed.len());
        let states: Vec<RobotState> = placed
            .iter()
            .map(|(r, p, m)| {
                let goal = going_to(*r).filter(|_| *m == Mode::GoingTo);
                mark_of_robot.push(goal.map(|g| g.id));
                RobotState {
                    map_from_robot: *p,
                    mode: goal.map_or(RobotMode::Explore, |g| RobotMode::GoTo {
                        x_m: g.global_m.0,
                        y_m: g.global_m.1,
                    }),
                    // Unused in exploration.
                    home_m: (0.0, 0.0),
                    previous_goal_m: self.goals_global_m.get(r).copied(),
                }
            })
            .collect();
        let index_of = |robot: RobotId| placed.iter().position(|(r, _, _)| *r == robot);
        let open: Vec<&AnyGoal> = marks
            .iter()
            .filter(|m| !mark_of_robot.contains(&Some(m.id)))
            .collect();
        let tasks: Vec<PointTask> = open
            .iter()
            .map(|m| PointTask {
                point_m: m.global_m,
                holder: self.holds.get(&m.id).and_then(|h| index_of(h.robot)),
                excluded: self
                    .declined
                    .get(&m.id)
                    .map(|(_, robots)| robots.iter().filter_map(|r| index_of(*r)).collect())
                    .unwrap_or_default(),
            })
            .collect();
        let plan = plan_goals_with_tasks(&cm, &frontiers, &states, &tasks, &autonomy.plan)?;
        self.record_tasks(now_ns, &open, &plan.tasks, placed);
        let weights = &autonomy.plan.weights;
        let out = placed
            .iter()
            .zip(plan.goals)
            .zip(mark_of_robot)
            .map(|(((robot, _, _), goal), going)| {
                let mark_goal = |id: u32, at_m: (f64, f64), path_cost: f64| {
                    #[allow(clippy::cast_possible_truncation)]
                    let g = AssignedGoal {
                        robot: *robot,
                        x_m: 0.0,
                        y_m: 0.0,
                        path_cost_m: path_cost.max(0.0) as f32,
                        gain_m2: 0.0,
                        cost: path_cost.max(0.0) as f32,
                        shared: false,
                        mark: Some(id),
                    };
                    Some((at_m, g))
                };
                if let Some(id) = going {
                    // Going there already: it keeps it whatever this map says.
                    let at_m = marks.iter().find(|m| m.id == id).map(|m| m.global_m);
                    let cost = if goal.kind == GoalKind::GoTo {
                        goal.path_cost
                    } else {
                        0.0
                    };
                    return (*robot, at_m.and_then(|at| mark_goal(id, at, cost)));
                }
                let assigned = match (goal.kind, goal.target) {
                    (GoalKind::Task { index }, Some(_)) => {
                        let m = open[index];
                        mark_goal(m.id, m.global_m, goal.path_cost)
                    }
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
                            mark: None,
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

    /// The takers of this round's open marks become their holders; an unreachable mark
    /// is warned about once.
    fn record_tasks(
        &mut self,
        now_ns: u64,
        open: &[&AnyGoal],
        outcomes: &[TaskOutcome],
        placed: &[(RobotId, Pose2, Mode)],
    ) {
        for (m, outcome) in open.iter().zip(outcomes) {
            match outcome {
                TaskOutcome::Taken { robot, kept } => {
                    self.warned.remove(&m.id);
                    let Some((robot, _, _)) = placed.get(*robot) else {
                        continue;
                    };
                    if !kept || self.holds.get(&m.id).is_none_or(|h| h.robot != *robot) {
                        self.counters.marks_handed += 1;
                        tracing::debug!(id = m.id, %robot, "goal mark for any robot handed out");
                        self.holds.insert(
                            m.id,
                            MarkHold {
                                robot: *robot,
                                handed_ns: now_ns,
                            },
                        );
                    }
                }
                TaskOutcome::Unreachable(why) => {
                    self.holds.remove(&m.id);
                    if let std::collections::btree_map::Entry::Vacant(e) = self.warned.entry(m.id) {
                        e.insert(m.global_m);
                        self.counters.marks_unreachable += 1;
                        tracing::warn!(
                            id = m.id,
                            x_m = m.global_m.0,
                            y_m = m.global_m.1,
                            ?why,
                            "goal mark for any robot unreachable on the global map: held until a robot can reach it"
                        );
                    }
                }
                TaskOutcome::Waiting => {
                    self.holds.remove(&m.id);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn candidate(robot: u16, mode: Mode, placed: bool) -> Candidate {
        Candidate {
            robot: RobotId(robot),
            global_from_local: placed.then(|| Pose2::new(0.0, 0.0, 0.0)),
            local_from_robot: Pose2::new(0.0, 0.0, 0.0),
            mode,
            goal_mark: None,
        }
    }

    /// A placed or unplaced robot reporting `GoingTo` goal mark `mark`.
    fn going(robot: u16, mark: u32, placed: bool) -> Candidate {
        Candidate {
            goal_mark: Some(mark),
            ..candidate(robot, Mode::GoingTo, placed)
        }
    }

    fn hold(a: &mut Assigner, robot: u16, handed_ns: u64) {
        a.holds.insert(
            4,
            MarkHold {
                robot: RobotId(robot),
                handed_ns,
            },
        );
    }

    #[test]
    fn a_taker_keeps_its_mark_until_it_leaves_the_split_or_does_not_go() {
        let mut a = Assigner::new(AssignmentOptions::default());
        let marks = [AnyGoal {
            id: 4,
            global_m: (1.0, 2.0),
        }];
        let holder = |a: &Assigner| a.holds().get(&4).map(|h| h.robot);
        // Going there (or holding it): kept however long it takes.
        hold(&mut a, 2, 0);
        a.update_holds(100 * S, &[going(2, 4, true)], &marks);
        assert_eq!(holder(&a), Some(RobotId(2)));
        // Still exploring just after it was handed the mark (it has not started): kept.
        hold(&mut a, 2, 100 * S);
        a.update_holds(105 * S, &[candidate(2, Mode::Exploring, true)], &marks);
        assert_eq!(holder(&a), Some(RobotId(2)));
        // Still exploring after the grace: it did not go; passed over until the mark moves.
        a.update_holds(110 * S, &[candidate(2, Mode::Exploring, true)], &marks);
        assert_eq!(holder(&a), None);
        assert!(a.declined[&4].1.contains(&RobotId(2)));
        let moved = [AnyGoal {
            id: 4,
            global_m: (3.0, 2.0),
        }];
        a.update_holds(111 * S, &[], &moved);
        assert!(!a.declined.contains_key(&4), "moved: a new instruction");
        // Paused / teleoperated / e-stopped / gone (not a candidate), or unplaced: passed
        // on, not declined.
        for c in [vec![], vec![going(2, 4, false)]] {
            hold(&mut a, 2, 100 * S);
            a.update_holds(101 * S, &c, &marks);
            assert_eq!(holder(&a), None, "{c:?}");
            assert!(!a.declined.contains_key(&4));
        }
        // The mark removed: the hold goes too.
        hold(&mut a, 2, 100 * S);
        a.update_holds(101 * S, &[going(2, 4, true)], &[]);
        assert_eq!(holder(&a), None);
        assert_eq!(a.counters().marks_released, 3);
    }

    #[test]
    fn a_taker_sent_elsewhere_gives_the_mark_up_at_once() {
        let marks = [AnyGoal {
            id: 4,
            global_m: (1.0, 2.0),
        }];
        // Going to an operator's go-to point (no goal mark), or to another mark (its
        // own): passed on within the grace, and passed over until the mark moves.
        for elsewhere in [candidate(2, Mode::GoingTo, true), going(2, 7, true)] {
            let mut a = Assigner::new(AssignmentOptions::default());
            hold(&mut a, 2, 100 * S);
            a.update_holds(101 * S, &[elsewhere], &marks);
            assert_eq!(a.holds().get(&4), None, "{elsewhere:?}");
            assert!(a.declined[&4].1.contains(&RobotId(2)));
            assert_eq!(a.counters().marks_released, 1);
        }
    }

    #[test]
    fn a_new_term_starts_from_the_takers_the_previous_master_named() {
        let mut a = Assigner::new(AssignmentOptions::default());
        let mut previous = meshslam_wire::samples::frontier_assignment();
        previous.goals[0].mark = Some(9);
        previous.goals[0].gain_m2 = 0.0;
        a.observe(&previous);
        let marks = [
            AnyGoal {
                id: 9,
                global_m: (0.0, 0.0),
            },
            AnyGoal {
                id: 0x0010_0007,
                global_m: (5.0, 0.0),
            },
        ];
        a.update_holds(
            S,
            &[going(1, 9, true), candidate(4, Mode::Exploring, true)],
            &marks,
        );
        let takers: Vec<(u32, RobotId)> = a.holds().iter().map(|(id, h)| (*id, h.robot)).collect();
        assert_eq!(takers, vec![(9, RobotId(1)), (0x0010_0007, RobotId(4))]);
        // Not again once this term has its own holds (or after it stopped).
        a.stop();
        assert!(a.holds().is_empty());
    }
}
