//! Who took each goal mark for any robot, as the masters' task splits say
//! (`map/assignment`, [`FrontierAssignment`]): the console shows the taker next to the
//! mark instead of a bare "any".
//!
//! Each master's latest round counts while it is valid (`valid_for_ms` after it arrived,
//! on this console's clock, as robots follow it). In a split mesh each part's master hands
//! the mark out, so a mark may show two takers until the parts join again: the console
//! shows what the mesh does, not what it should do.

use std::collections::{BTreeMap, BTreeSet};

use meshslam_wire::FrontierAssignment;

/// One master's latest round, as far as goal marks go.
#[derive(Debug)]
struct Round {
    round: u64,
    expires_ns: u64,
    /// Mark id → the robot it was handed to.
    takers: BTreeMap<u32, u16>,
}

/// See the module docs.
#[derive(Debug, Default)]
pub struct Takers {
    /// By master robot id.
    rounds: BTreeMap<u16, Round>,
}

impl Takers {
    /// An assignment arrived at `now_ns`. Returns the marks whose takers changed (an
    /// older round of the same master is ignored while the newer one is valid: a master
    /// that restarted counts its rounds from the start again).
    pub fn on_assignment(&mut self, a: &FrontierAssignment, now_ns: u64) -> BTreeSet<u32> {
        let master = a.master.0;
        if self
            .rounds
            .get(&master)
            .is_some_and(|r| a.round < r.round && now_ns < r.expires_ns)
        {
            return BTreeSet::new();
        }
        let takers: BTreeMap<u32, u16> = a.mark_takers().map(|(m, r)| (m, r.0)).collect();
        let changed = changed(self.rounds.get(&master).map(|r| &r.takers), &takers);
        let round = Round {
            round: a.round,
            expires_ns: now_ns.saturating_add(u64::from(a.valid_for_ms) * 1_000_000),
            takers,
        };
        self.rounds.insert(master, round);
        changed
    }

    /// Drops rounds no longer valid at `now_ns`; returns the marks whose takers changed.
    pub fn expire(&mut self, now_ns: u64) -> BTreeSet<u32> {
        let mut marks = BTreeSet::new();
        self.rounds.retain(|_, r| {
            let keep = now_ns < r.expires_ns;
            if !keep {
                marks.extend(r.takers.keys().copied());
            }
            keep
        });
        marks
    }

    /// The robots that took mark `id` (ascending; two only in a split mesh).
    pub fn of(&self, id: u32) -> Vec<u16> {
        let set: BTreeSet<u16> = self
            .rounds
            .values()
            .filter_map(|r| r.takers.get(&id).copied())
            .collect();
        set.into_iter().collect()
    }
}

/// The marks whose taker differs between two rounds of one master (`before`: none yet).
fn changed(before: Option<&BTreeMap<u32, u16>>, a: &BTreeMap<u32, u16>) -> BTreeSet<u32> {
    let empty = BTreeMap::new();
    let b = before.unwrap_or(&empty);
    b.keys()
        .chain(a.keys())
        .filter(|id| b.get(id) != a.get(id))
        .copied()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshslam_wire::RobotId;

    const MS: u64 = 1_000_000;

    fn assignment(master: u16, round: u64, marks: &[(u16, u32)]) -> FrontierAssignment {
        let mut a = meshslam_wire::samples::frontier_assignment();
        a.master = RobotId(master);
        a.round = round;
        a.valid_for_ms = 7_500;
        let template = a.goals[0];
        a.goals = marks
            .iter()
            .map(|&(robot, mark)| meshslam_wire::AssignedGoal {
                robot: RobotId(robot),
                mark: Some(mark),
                gain_m2: 0.0,
                shared: false,
                ..template
            })
            .collect();
        a
    }

    #[test]
    fn a_taker_shows_while_the_round_is_valid_and_moves_with_the_next_round() {
        let mut t = Takers::default();
        let changed = t.on_assignment(&assignment(1, 5, &[(2, 9)]), 0);
        assert_eq!(changed, BTreeSet::from([9]));
        assert_eq!(t.of(9), vec![2]);
        // The same round again changes nothing; an older round is ignored.
        assert!(t.on_assignment(&assignment(1, 5, &[(2, 9)]), MS).is_empty());
        assert!(t.on_assignment(&assignment(1, 4, &[(3, 9)]), MS).is_empty());
        assert_eq!(t.of(9), vec![2]);
        // Handed on.
        assert_eq!(
            t.on_assignment(&assignment(1, 6, &[(3, 9)]), 2 * MS),
            BTreeSet::from([9])
        );
        assert_eq!(t.of(9), vec![3]);
        // Nothing heard for longer than the round is valid: no taker shown.
        assert!(t.expire(7_000 * MS).is_empty());
        assert_eq!(t.expire(7_503 * MS), BTreeSet::from([9]));
        assert!(t.of(9).is_empty());
        // A restarted master counts from round 1 again.
        t.on_assignment(&assignment(1, 9, &[(2, 9)]), 8_000 * MS);
        assert!(
            t.on_assignment(&assignment(1, 1, &[(3, 9)]), 9_000 * MS)
                .is_empty()
        );
        t.on_assignment(&assignment(1, 1, &[(3, 9)]), 15_501 * MS);
        assert_eq!(t.of(9), vec![3]);
    }

    #[test]
    fn two_masters_of_a_split_mesh_show_two_takers() {
        let mut t = Takers::default();
        t.on_assignment(&assignment(1, 5, &[(2, 9)]), 0);
        t.on_assignment(&assignment(3, 1, &[(4, 9)]), 0);
        assert_eq!(t.of(9), vec![2, 4]);
        assert!(t.of(10).is_empty());
    }
}
