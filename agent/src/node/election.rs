//! Master election: deterministic, without a protocol of its own. The candidates are this
//! robot (when master-eligible) and every peer robot whose liveliness token is present
//! (Zenoh liveliness reflects the connected component) and whose latest sub-map index
//! says it is master-eligible (eligibility is configuration; liveliness alone decides
//! who is there). The master is the lowest robot id among them. Every node of
//! a component sees the same tokens, so it picks the same master; when two components
//! join, both see the union and the higher of the two masters steps down at its next
//! poll. When the master vanishes its token goes with it and the next lowest takes over.

use std::collections::BTreeSet;

use meshslam_wire::{RobotId, RobotRole};

/// Why a node holds its role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoleReason {
    /// Not decided yet (no poll ran).
    Undecided,
    /// This robot is the lowest-id live eligible robot it sees.
    LowestEligible,
    /// Another robot, `master`, has a lower id among the live eligible ones.
    LowerEligibleAlive,
    /// This robot may not be master and sees no eligible robot: no global map.
    NoEligibleRobot,
}

/// The outcome of an election.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Decision {
    pub role: RobotRole,
    pub master: Option<RobotId>,
    /// The live eligible robots considered, sorted (this robot included when eligible).
    pub candidates: Vec<RobotId>,
    pub reason: RoleReason,
}

impl Decision {
    fn undecided() -> Self {
        Self {
            role: RobotRole::Follower,
            master: None,
            candidates: Vec::new(),
            reason: RoleReason::Undecided,
        }
    }
}

/// Chooses the master among `me` (if `eligible`) and the live eligible `peers`.
pub fn decide(me: RobotId, eligible: bool, peers: &BTreeSet<RobotId>) -> Decision {
    let mut candidates: BTreeSet<RobotId> = peers.iter().copied().filter(|p| *p != me).collect();
    if eligible {
        candidates.insert(me);
    }
    let candidates: Vec<RobotId> = candidates.into_iter().collect();
    match candidates.first().copied() {
        Some(m) if m == me => Decision {
            role: RobotRole::Master,
            master: Some(m),
            candidates,
            reason: RoleReason::LowestEligible,
        },
        Some(m) => Decision {
            role: RobotRole::Follower,
            master: Some(m),
            candidates,
            reason: RoleReason::LowerEligibleAlive,
        },
        None => Decision {
            role: RobotRole::Follower,
            master: None,
            candidates,
            reason: RoleReason::NoEligibleRobot,
        },
    }
}

/// The current decision and when it last changed.
#[derive(Debug, Clone)]
pub struct Election {
    me: RobotId,
    eligible: bool,
    current: Decision,
    changed_ns: Option<u64>,
    changes: u64,
}

impl Election {
    pub fn new(me: RobotId, eligible: bool) -> Self {
        Self {
            me,
            eligible,
            current: Decision::undecided(),
            changed_ns: None,
            changes: 0,
        }
    }

    pub fn eligible(&self) -> bool {
        self.eligible
    }

    pub fn current(&self) -> &Decision {
        &self.current
    }

    pub fn role(&self) -> RobotRole {
        self.current.role
    }

    pub fn master(&self) -> Option<RobotId> {
        self.current.master
    }

    /// When the master last changed (this node's clock).
    pub fn changed_ns(&self) -> Option<u64> {
        self.changed_ns
    }

    /// How many times the master changed.
    pub fn changes(&self) -> u64 {
        self.changes
    }

    /// Re-runs the election at `now_ns`; true when the master changed.
    pub fn update(&mut self, now_ns: u64, eligible_peers: &BTreeSet<RobotId>) -> bool {
        let next = decide(self.me, self.eligible, eligible_peers);
        let changed = next.master != self.current.master;
        if changed {
            self.changes += 1;
            self.changed_ns = Some(now_ns);
            tracing::debug!(
                me = %self.me,
                master = ?next.master,
                candidates = ?next.candidates,
                reason = ?next.reason,
                "master changed"
            );
        }
        self.current = next;
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(ids: &[u16]) -> BTreeSet<RobotId> {
        ids.iter().copied().map(RobotId).collect()
    }

    #[test]
    fn lowest_live_eligible_robot_is_master_in_each_component() {
        // {1, 2} | {3}: 1 leads its side, 3 its own.
        let d1 = decide(RobotId(1), true, &set(&[2]));
        let d2 = decide(RobotId(2), true, &set(&[1]));
        let d3 = decide(RobotId(3), true, &set(&[]));
        assert_eq!(d1.role, RobotRole::Master);
        assert_eq!(d1.reason, RoleReason::LowestEligible);
        assert_eq!(d2.master, Some(RobotId(1)));
        assert_eq!(d2.reason, RoleReason::LowerEligibleAlive);
        assert_eq!(d3.role, RobotRole::Master);
        // Healed: one master remains.
        let all = [1, 2, 3].map(|r| {
            let others: Vec<u16> = [1, 2, 3].into_iter().filter(|o| *o != r).collect();
            decide(RobotId(r), true, &set(&others))
        });
        assert!(all.iter().all(|d| d.master == Some(RobotId(1))));
        assert_eq!(
            all.iter().filter(|d| d.role == RobotRole::Master).count(),
            1
        );
        assert_eq!(all[2].candidates, vec![RobotId(1), RobotId(2), RobotId(3)]);
    }

    #[test]
    fn ineligible_robots_follow_and_failover_takes_the_next() {
        let d = decide(RobotId(1), false, &set(&[]));
        assert_eq!((d.role, d.master), (RobotRole::Follower, None));
        assert_eq!(d.reason, RoleReason::NoEligibleRobot);
        let d = decide(RobotId(1), false, &set(&[4, 2]));
        assert_eq!(d.master, Some(RobotId(2)));
        let mut e = Election::new(RobotId(3), true);
        assert!(e.update(10, &set(&[2])));
        assert!(!e.update(20, &set(&[2])));
        assert_eq!(e.role(), RobotRole::Follower);
        // Master 2 dies.
        assert!(e.update(30, &set(&[])));
        assert_eq!(e.role(), RobotRole::Master);
        assert_eq!(e.changed_ns(), Some(30));
        assert_eq!(e.changes(), 2);
    }
}
