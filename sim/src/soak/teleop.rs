//! The operator at the console: a steady stream of commands, each one followed until the
//! robot took it. Robots are driven in turn: a short teleop twist, then `Explore` one slot
//! later (a teleop pauses exploration until a mission command resumes it); a robot found
//! paused with no command on its way is sent `Explore` again.
//!
//! Each command is published from the console's mesh node; what the mesh does with it is
//! read off the control-class counters around that one publication (only the target robot
//! subscribes to its command key): scheduled for delivery, dropped by the radio draw, or
//! unreachable. A scheduled command must reach the robot's core (its command counters go
//! up) within [`DELIVERY_DEADLINE_NS`]; one that does not is lost.

use std::collections::{BTreeMap, VecDeque};

use meshslam_agent::node::{Outbound, TrafficClass};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{Command, Envelope, MissionCommand, MissionId, Mode, NodeId, RobotId, encode};
use serde::Serialize;

use crate::mission::engine::Engine;

/// A scheduled command not taken by the robot within this is lost.
pub const DELIVERY_DEADLINE_NS: u64 = 2_000_000_000;
/// Teleop commands last this long (well under the agent's 500 ms horizon).
const TELEOP_TTL_NS: u64 = 300_000_000;

/// What became of the commands.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TeleopTally {
    /// Published by the console (teleop twists and `Explore` resumes).
    pub sent: u64,
    pub sent_teleop: u64,
    /// Scheduled for delivery by the mesh, and of those: taken by the robot's core, and
    /// lost (not taken within the deadline).
    pub scheduled: u64,
    pub delivered: u64,
    pub lost: u64,
    /// Taken but refused by the robot (an expired teleop, for example).
    pub rejected: u64,
    /// Dropped by the radio model's loss draw (a radio fault, not a queue).
    pub radio_lost: u64,
    /// Target not reachable from the console at that moment (nothing sent: skipped).
    pub skipped_unreachable: u64,
    pub unreachable: u64,
    /// Worst and mean time from publication to the robot's core, ms.
    pub max_latency_ms: f64,
    pub mean_latency_ms: f64,
}

#[derive(Debug)]
struct Pending {
    sent_ns: u64,
    /// The robot's taken-command count once it has this one.
    expect_taken: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct Operator {
    mission: MissionId,
    period_ns: u64,
    next_ns: u64,
    slot: u64,
    /// Robot index driven by the last teleop, waiting for its `Explore`.
    resume: Option<usize>,
    next_robot: usize,
    seq: BTreeMap<usize, u64>,
    /// Per robot: commands scheduled and not yet taken, oldest first.
    pending: BTreeMap<usize, VecDeque<Pending>>,
    /// Per robot: when the last command was sent to it.
    last_sent_ns: BTreeMap<usize, u64>,
    latency_sum_ns: u128,
    pub tally: TeleopTally,
}

fn taken(engine: &Engine, robot: usize) -> Option<(u64, u64)> {
    let c = engine.robots.get(robot)?.node.as_ref()?.counters();
    Some((
        c.commands_applied + c.commands_rejected,
        c.commands_rejected,
    ))
}

impl Operator {
    /// Commands at `rate_hz`, starting after `start_ns`.
    pub fn new(mission: MissionId, rate_hz: f64, start_ns: u64) -> Self {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let period_ns = (1e9 / rate_hz.max(1e-3)) as u64;
        Self {
            mission,
            period_ns,
            next_ns: start_ns,
            slot: 0,
            resume: None,
            next_robot: 0,
            seq: BTreeMap::new(),
            pending: BTreeMap::new(),
            last_sent_ns: BTreeMap::new(),
            latency_sum_ns: 0,
            tally: TeleopTally::default(),
        }
    }

    /// Before a tick at `now_ns`: the commands due (none after `stop_ns`, so the last
    /// ones can still arrive).
    pub fn before_tick(&mut self, engine: &mut Engine, now_ns: u64, stop_ns: u64) {
        if now_ns < self.next_ns || now_ns > stop_ns {
            return;
        }
        self.next_ns = now_ns + self.period_ns;
        self.slot += 1;
        let n = engine.robots.len();
        let console = engine.net.nodes().len() - 1;
        // Robots left paused (their resume was lost on the radio): resume them first.
        for r in 0..n {
            let quiet = self
                .last_sent_ns
                .get(&r)
                .is_some_and(|&t| now_ns.saturating_sub(t) > DELIVERY_DEADLINE_NS);
            let paused = engine.robots[r]
                .node
                .as_ref()
                .is_some_and(|node| node.mode(now_ns) == Mode::Paused);
            if quiet && paused && engine.net.reachable(console, r) {
                self.send(engine, now_ns, r, Command::Mission(MissionCommand::Explore));
            }
        }
        if let Some(r) = self.resume.take() {
            self.send(engine, now_ns, r, Command::Mission(MissionCommand::Explore));
            return;
        }
        let r = self.next_robot;
        self.next_robot = (r + 1) % n.max(1);
        if !engine.net.reachable(console, r) {
            self.tally.skipped_unreachable += 1;
            return;
        }
        // A gentle turn in place: the robot stays where exploration left it.
        let cmd = Command::Teleop {
            v_mps: 0.0,
            omega_radps: 0.2,
            expires_at_ns: now_ns + TELEOP_TTL_NS,
        };
        self.tally.sent_teleop += 1;
        self.send(engine, now_ns, r, cmd);
        self.resume = Some(r);
    }

    fn send(&mut self, engine: &mut Engine, now_ns: u64, robot: usize, cmd: Command) {
        #[allow(clippy::cast_possible_truncation)]
        let id = RobotId(robot as u16 + 1);
        let seq = self.seq.entry(robot).or_insert(0);
        let env = Envelope::new(NodeId::Console(0), *seq, now_ns, cmd);
        *seq += 1;
        let Ok(bytes) = encode(&env) else {
            tracing::error!("a console command did not encode");
            return;
        };
        let out = Outbound {
            key: keys::robot(&self.mission, id, Topic::Cmd),
            bytes,
            class: TrafficClass::Control,
        };
        let before = engine
            .net
            .stats()
            .get("control")
            .copied()
            .unwrap_or_default();
        let console = engine.net.nodes().len() - 1;
        engine.net.publish(now_ns, console, &out);
        let after = engine
            .net
            .stats()
            .get("control")
            .copied()
            .unwrap_or_default();
        self.tally.sent += 1;
        self.last_sent_ns.insert(robot, now_ns);
        if after.delivered > before.delivered {
            self.tally.scheduled += 1;
            let base = engine.robots[robot].node.as_ref().map_or(0, |n| {
                let c = n.counters();
                c.commands_applied + c.commands_rejected
            });
            // The robot's count when all earlier pending ones and this one are taken.
            let ahead = self.pending.get(&robot).map_or(0, VecDeque::len) as u64;
            self.pending.entry(robot).or_default().push_back(Pending {
                sent_ns: now_ns,
                expect_taken: base + ahead + 1,
            });
        } else if after.lost > before.lost {
            self.tally.radio_lost += 1;
        } else {
            self.tally.unreachable += 1;
        }
    }

    /// After a tick that ended at `now_ns`: which pending commands the robots took.
    pub fn after_tick(&mut self, engine: &Engine, now_ns: u64) {
        for (&robot, queue) in &mut self.pending {
            let (count, _) = taken(engine, robot).unwrap_or((0, 0));
            while let Some(p) = queue.front() {
                if count >= p.expect_taken {
                    let lat = now_ns.saturating_sub(p.sent_ns);
                    self.latency_sum_ns += u128::from(lat);
                    self.tally.delivered += 1;
                    #[allow(clippy::cast_precision_loss)]
                    let ms = lat as f64 * 1e-6;
                    self.tally.max_latency_ms = self.tally.max_latency_ms.max(ms);
                } else if now_ns.saturating_sub(p.sent_ns) > DELIVERY_DEADLINE_NS {
                    self.tally.lost += 1;
                    tracing::warn!(
                        robot = robot + 1,
                        sent_ns = p.sent_ns,
                        "console command lost"
                    );
                } else {
                    break;
                }
                queue.pop_front();
            }
        }
    }

    /// Final figures (the robots' refusals read off their counters).
    pub fn finish(&mut self, engine: &Engine) -> TeleopTally {
        self.tally.rejected = (0..engine.robots.len())
            .filter_map(|r| taken(engine, r))
            .map(|(_, rejected)| rejected)
            .sum();
        if self.tally.delivered > 0 {
            #[allow(clippy::cast_precision_loss)]
            let mean = self.latency_sum_ns as f64 / self.tally.delivered as f64 * 1e-6;
            self.tally.mean_latency_ms = mean;
        }
        self.tally.clone()
    }
}
