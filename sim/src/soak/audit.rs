//! Zero sub-maps lost: every sub-map a robot finished, and who holds it at the end.
//!
//! Each tick records the robots' newly finished own sub-maps (with when) and, per pair of
//! robots, since when they have been reachable without a break. At the end a sub-map is
//! owed to robot `r` when it was finished at least `settle` before the end by a robot that
//! has been reachable from `r` for at least `settle`; a sub-map owed and not held is lost.
//! (A lower bound: sub-maps also travel through third robots, which only adds holders.)

use std::collections::BTreeMap;

use meshslam_wire::{RobotId, SubmapId};
use serde::Serialize;

use crate::mission::engine::Engine;

/// Most lost sub-maps listed by name in the report.
const MAX_LISTED: usize = 20;

/// The end-of-run sub-map figures.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct SubmapTally {
    /// Sub-maps finished by all robots.
    pub finished: u64,
    /// Finished at least `settle` before the end.
    pub settled: u64,
    /// Held by every robot.
    pub held_by_all: u64,
    /// Held by the master at the end (the one most robots name).
    pub master: Option<u16>,
    pub held_by_master: u64,
    /// (robot, sub-map) pairs owed (see the module docs), and those not held: lost.
    pub owed: u64,
    pub lost: u64,
    /// Up to 20 lost pairs as `robot-R lacks P/S`.
    pub lost_listed: Vec<String>,
    /// Sub-maps refused for another content under a held id, over all robots (a
    /// sub-map held twice would show here).
    pub conflicts: u64,
    /// Copies held over all robots (each robot holds an id once).
    pub copies: u64,
}

/// See the module docs.
#[derive(Debug, Default)]
pub struct Audit {
    finished_ns: BTreeMap<SubmapId, u64>,
    last_seq: BTreeMap<usize, u32>,
    /// `[a][b]`: since when a and b are reachable without a break.
    together_since: Vec<Vec<Option<u64>>>,
}

impl Audit {
    /// After a tick that ended at `now_ns`.
    pub fn after_tick(&mut self, engine: &Engine, now_ns: u64) {
        let n = engine.robots.len();
        if self.together_since.len() != n {
            self.together_since = vec![vec![None; n]; n];
        }
        for (i, r) in engine.robots.iter().enumerate() {
            let Some(node) = r.node.as_ref() else {
                continue;
            };
            let Some(last) = node.replication().last_seq_of(r.id) else {
                continue;
            };
            let first = self.last_seq.get(&i).map_or(0, |s| s + 1);
            for seq in first..=last {
                self.finished_ns
                    .entry(SubmapId { robot: r.id, seq })
                    .or_insert(now_ns);
            }
            self.last_seq.insert(i, last);
        }
        for a in 0..n {
            for b in 0..n {
                let up = a == b || engine.net.reachable(a, b);
                let cell = &mut self.together_since[a][b];
                *cell = match (*cell, up) {
                    (Some(t), true) => Some(t),
                    (None, true) => Some(now_ns),
                    (_, false) => None,
                };
            }
        }
    }

    /// The figures at `end_ns`.
    pub fn finish(&self, engine: &Engine, end_ns: u64, settle_ns: u64) -> SubmapTally {
        let mut t = SubmapTally {
            finished: self.finished_ns.len() as u64,
            ..SubmapTally::default()
        };
        let cutoff = end_ns.saturating_sub(settle_ns);
        let mut masters: BTreeMap<u16, usize> = BTreeMap::new();
        for r in &engine.robots {
            if let Some(m) = r.node.as_ref().and_then(|n| n.election().master()) {
                *masters.entry(m.0).or_insert(0) += 1;
            }
            if let Some(node) = &r.node {
                let c = node.replication().counters();
                t.conflicts += c.conflicting_submaps;
                t.copies += node.replication().len() as u64;
            }
        }
        t.master = masters
            .iter()
            .max_by_key(|(id, n)| (**n, std::cmp::Reverse(**id)))
            .map(|(id, _)| *id);
        let index_of = |robot: RobotId| usize::from(robot.0).saturating_sub(1);
        for (&id, &done_ns) in &self.finished_ns {
            let holds = |r: usize| {
                engine.robots[r]
                    .node
                    .as_ref()
                    .is_some_and(|n| n.replication().holds(id))
            };
            let all = (0..engine.robots.len()).all(holds);
            t.held_by_all += u64::from(all);
            if let Some(m) = t.master
                && holds(usize::from(m).saturating_sub(1))
            {
                t.held_by_master += 1;
            }
            if done_ns > cutoff {
                continue;
            }
            t.settled += 1;
            let producer = index_of(id.robot);
            for r in 0..engine.robots.len() {
                let owed = r != producer
                    && self
                        .together_since
                        .get(producer)
                        .and_then(|row| row.get(r))
                        .copied()
                        .flatten()
                        .is_some_and(|since| since <= cutoff);
                if !owed {
                    continue;
                }
                t.owed += 1;
                if !holds(r) {
                    t.lost += 1;
                    if t.lost_listed.len() < MAX_LISTED {
                        t.lost_listed.push(format!(
                            "robot-{} lacks {}/{}",
                            r + 1,
                            id.robot.0,
                            id.seq
                        ));
                    }
                }
            }
        }
        t
    }
}
