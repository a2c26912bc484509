//! The master's frontier assignment (the origin paper's task split, Eqs. 2-7, over the
//! global map): one goal per placed robot, each in that robot's own local frame, published
//! on `map/assignment` at a bounded rate. A robot drives to its goal while the assignment
//! is fresh and comes from the master its election chose; otherwise it splits the tasks
//! with itself alone on its local map.
//!
//! A goal is a frontier, or (`mark` set, since protocol version 3) one of the operator's
//! goal marks for no robot in particular, which outrank frontiers: each such mark is
//! handed to exactly one robot, which goes there and holds it as if the mark named it.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::ids::RobotId;
use crate::msg::map::MAX_PLACED_ROBOTS;
use crate::msg::status::MapVersion;
use crate::validate::{finite, max_len, non_negative};

/// Longest validity an assignment may claim (a minute).
pub const MAX_ASSIGNMENT_VALID_MS: u32 = 60_000;

/// One robot's assigned goal: a frontier, or a goal mark for any robot (`mark`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AssignedGoal {
    pub robot: RobotId,
    /// The goal point in the robot's LOCAL map frame (the master converted it with the
    /// robot's `global_from_local` placement of `version`): the frontier's goal cell, or
    /// the mark's own point.
    pub x_m: f32,
    pub y_m: f32,
    /// Costmap-weighted path length on the global map from the robot to the goal.
    pub path_cost_m: f32,
    /// The frontier's expected information gain (0 for a mark).
    pub gain_m2: f32,
    /// The assignment cost `w_d · path_cost_m − w_g · gain_m2` (may be negative; the
    /// path cost for a mark).
    pub cost: f32,
    /// Another robot was sent to the same frontier (more robots than frontiers; never for
    /// a mark).
    pub shared: bool,
    /// The id of the operator's goal mark (`mark/<id>`, a goal for no robot in
    /// particular) this goal is; `None` for a frontier. Each mark goes to one robot.
    pub mark: Option<u32>,
}

impl AssignedGoal {
    /// Whether this is a frontier (not a goal mark).
    pub fn is_frontier(&self) -> bool {
        self.mark.is_none()
    }
}

/// See the module docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrontierAssignment {
    /// The global map version the split was computed on.
    pub version: MapVersion,
    /// The master that computed it.
    pub master: RobotId,
    /// Assignment round of this master, +1 a round (a robot takes a round once).
    pub round: u64,
    /// How long after receiving it a robot may follow it (measured on the receiver's
    /// clock: no clocks are compared); `1..=MAX_ASSIGNMENT_VALID_MS`.
    pub valid_for_ms: u32,
    /// Frontiers found on the global map this round.
    pub frontiers: u32,
    /// Placed robots that got a goal (a frontier, or a goal mark), sorted by robot,
    /// distinct; a mark is given to one robot at most.
    pub goals: Vec<AssignedGoal>,
    /// Placed, exploring robots with no reachable frontier on the global map (sorted,
    /// distinct): they fall back to their own split.
    pub unreachable: Vec<RobotId>,
    /// Robots the master hears but has not placed in the global frame yet (no
    /// inter-robot constraint; sorted, distinct): they explore on their own.
    pub unplaced: Vec<RobotId>,
}

impl FrontierAssignment {
    /// This robot's goal, if it got one.
    pub fn goal_of(&self, robot: RobotId) -> Option<&AssignedGoal> {
        self.goals
            .binary_search_by(|g| g.robot.cmp(&robot))
            .ok()
            .map(|i| &self.goals[i])
    }

    /// Who was given goal mark `mark`, if anyone.
    pub fn taker_of(&self, mark: u32) -> Option<RobotId> {
        self.mark_takers()
            .find(|&(m, _)| m == mark)
            .map(|(_, robot)| robot)
    }

    /// Every goal mark handed out this round, with the robot it went to.
    pub fn mark_takers(&self) -> impl Iterator<Item = (u32, RobotId)> + '_ {
        self.goals
            .iter()
            .filter_map(|g| g.mark.map(|m| (m, g.robot)))
    }
}

fn strictly_sorted(
    field: &'static str,
    ids: impl Iterator<Item = RobotId>,
) -> Result<(), WireError> {
    let ids: Vec<RobotId> = ids.collect();
    if ids.windows(2).any(|w| w[0] >= w[1]) {
        return Err(WireError::invalid(
            field,
            "robots not strictly sorted (sorted, distinct)",
        ));
    }
    Ok(())
}

impl Message for FrontierAssignment {
    const KIND: MessageKind = MessageKind::FrontierAssignment;

    fn validate(&self) -> Result<(), WireError> {
        if !(1..=MAX_ASSIGNMENT_VALID_MS).contains(&self.valid_for_ms) {
            return Err(WireError::invalid(
                "valid_for_ms",
                format!(
                    "{} is outside 1..={MAX_ASSIGNMENT_VALID_MS}",
                    self.valid_for_ms
                ),
            ));
        }
        max_len("goals", self.goals.len(), MAX_PLACED_ROBOTS)?;
        max_len("unreachable", self.unreachable.len(), MAX_PLACED_ROBOTS)?;
        max_len("unplaced", self.unplaced.len(), MAX_PLACED_ROBOTS)?;
        for g in &self.goals {
            finite("goals.x_m", g.x_m)?;
            finite("goals.y_m", g.y_m)?;
            non_negative("goals.path_cost_m", g.path_cost_m)?;
            non_negative("goals.gain_m2", g.gain_m2)?;
            finite("goals.cost", g.cost)?;
            if g.mark.is_some() && (g.shared || g.gain_m2 != 0.0) {
                return Err(WireError::invalid(
                    "goals.mark",
                    "a goal mark is neither shared nor has an information gain",
                ));
            }
        }
        let mut marks: Vec<u32> = self.goals.iter().filter_map(|g| g.mark).collect();
        marks.sort_unstable();
        if marks.windows(2).any(|w| w[0] == w[1]) {
            return Err(WireError::invalid(
                "goals.mark",
                "a goal mark is given to more than one robot",
            ));
        }
        strictly_sorted("goals", self.goals.iter().map(|g| g.robot))?;
        strictly_sorted("unreachable", self.unreachable.iter().copied())?;
        strictly_sorted("unplaced", self.unplaced.iter().copied())?;
        let mut all: Vec<RobotId> = self
            .goals
            .iter()
            .map(|g| g.robot)
            .chain(self.unreachable.iter().copied())
            .chain(self.unplaced.iter().copied())
            .collect();
        all.sort_unstable();
        if all.windows(2).any(|w| w[0] == w[1]) {
            return Err(WireError::invalid(
                "goals",
                "a robot is listed in more than one of goals, unreachable, unplaced",
            ));
        }
        if self.frontiers == 0 && self.goals.iter().any(AssignedGoal::is_frontier) {
            return Err(WireError::invalid(
                "frontiers",
                "frontier goals without frontiers",
            ));
        }
        Ok(())
    }
}
