//! What the merge consumes and reports: robots, sub-map keys, intra- and inter-robot
//! constraints.

use crate::pose::Pose2;
use crate::pose_graph::Mat3;
use crate::submap::{Submap, SubmapIndex};
use std::fmt;
use std::sync::Arc;

/// A robot's id (the mesh's robot id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RobotId(pub u32);

/// One sub-map of one robot. Ordered by robot, then index: the canonical order of
/// everything the merge builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SubmapKey {
    pub robot: RobotId,
    pub index: SubmapIndex,
}

impl SubmapKey {
    #[must_use]
    pub const fn new(robot: u32, index: u32) -> Self {
        Self {
            robot: RobotId(robot),
            index: SubmapIndex(index),
        }
    }
}

impl fmt::Display for SubmapKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "r{}s{}", self.robot.0, self.index.0)
    }
}

/// A finished sub-map handed to the merge.
#[derive(Debug, Clone)]
pub struct MergeSubmap {
    pub key: SubmapKey,
    /// The sub-map's pose in its robot's own frame (the robot's best estimate when it
    /// finished the sub-map); robots' frames are unrelated to each other.
    pub robot_from_submap: Pose2,
    pub submap: Arc<Submap>,
    /// SHA-256 of the sub-map's canonical content (see [`super::version::submap_content_hash`]);
    /// what the map version is computed from.
    pub content_hash: [u8; 32],
}

/// A relative pose between two sub-maps of the same robot, from its local pose graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntraConstraint {
    pub robot: RobotId,
    pub from: SubmapIndex,
    pub to: SubmapIndex,
    /// Pose of sub-map `to` in sub-map `from`'s frame.
    pub from_from_to: Pose2,
    /// Inverse covariance of `(x, y, θ)`.
    pub information: Mat3,
}

impl IntraConstraint {
    #[must_use]
    pub fn from_key(&self) -> SubmapKey {
        SubmapKey {
            robot: self.robot,
            index: self.from,
        }
    }

    #[must_use]
    pub fn to_key(&self) -> SubmapKey {
        SubmapKey {
            robot: self.robot,
            index: self.to,
        }
    }
}

/// The chain of a robot's consecutive sub-maps as intra-robot constraints, from their poses
/// in the robot's frame (e.g. `Slam::submaps()` after the robot's own optimisation).
/// `submaps` may come in any order; they are sorted by index.
#[must_use]
pub fn chain_constraints(
    robot: RobotId,
    submaps: &[(SubmapIndex, Pose2)],
    information: Mat3,
) -> Vec<IntraConstraint> {
    let mut sorted = submaps.to_vec();
    sorted.sort_by_key(|(index, _)| *index);
    sorted
        .windows(2)
        .map(|w| IntraConstraint {
            robot,
            from: w[0].0,
            to: w[1].0,
            from_from_to: w[0].1.between(&w[1].1),
            information,
        })
        .collect()
}

/// An inter-robot constraint's id: the pair of sub-maps it joins (at most one constraint per
/// pair), `a < b`. The same on every node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct InterConstraintId {
    pub a: SubmapKey,
    pub b: SubmapKey,
}

impl fmt::Display for InterConstraintId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}-{}", self.a, self.b)
    }
}

/// Where an inter-robot constraint stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum InterStatus {
    /// In the maximum consistent set of its robot pair and in the graph.
    Accepted,
    /// Not in the maximum consistent set (or the set was too small to trust).
    RejectedByConsistency,
    /// In the consistent set, but the optimised graph disagreed with it (robust check).
    RejectedByGraph,
    /// The operator rejected it; it stays out until un-rejected.
    RejectedByOperator,
}

/// An inter-robot match as the operator sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InterConstraint {
    pub id: InterConstraintId,
    /// Pose of sub-map `b` in sub-map `a`'s frame.
    pub a_from_b: Pose2,
    /// Mean probability of `a`'s points in `b` at the match (0..1).
    pub score: f64,
    /// Mean probability of `b`'s points in `a` at the inverse (0..1).
    pub reverse_score: f64,
    pub status: InterStatus,
}
