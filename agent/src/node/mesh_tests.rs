//! In-process multi-robot tests of replication, election and the global map: three
//! [`RobotNode`]s on the agent's synthetic drive (real local SLAM, real merge), joined by
//! an in-memory mesh that delivers each outbound message to the nodes whose subscriptions
//! match its key and that are in the sender's connected component, and that raises and
//! drops liveliness as components change (what Zenoh liveliness does). Time is simulated
//! (100 ms steps); every wait is bounded in simulated time.

use std::collections::{BTreeMap, BTreeSet};

use meshslam_slam::options::SlamOptions;
use meshslam_wire::{FrontierAssignment, MissionId, RobotId, RobotRole, SubmapId, decode};

use super::autonomy::GoalSource;
use super::master::{MasterOptions, MergeExecution};
use super::replication::ReplicationOptions;
use super::{NodeOptions, RobotNode, SensorInput};
use crate::command::TeleopLimits;
use crate::config::Rates;
use crate::drive::synthetic::{SyntheticDrive, SyntheticParams};
use crate::drive::{Motion, SensorDriver};

const STEP_NS: u64 = 100_000_000;

/// Zenoh key expression matching for the shapes meshslam uses (`*` one chunk, `**` any).
fn matches(pattern: &str, key: &str) -> bool {
    fn go(p: &[&str], k: &[&str]) -> bool {
        match (p.first(), k.first()) {
            (None, None) => true,
            (Some(&"**"), _) => go(&p[1..], k) || (!k.is_empty() && go(p, &k[1..])),
            (Some(&"*"), Some(_)) => go(&p[1..], &k[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &k[1..]),
            _ => false,
        }
    }
    let p: Vec<&str> = pattern.split('/').collect();
    let k: Vec<&str> = key.split('/').collect();
    go(&p, &k)
}

struct Robot {
    node: RobotNode,
    drive: SyntheticDrive,
    up: bool,
    /// Feeds sensors (false: the robot stopped mapping).
    mapping: bool,
}

struct Mesh {
    robots: Vec<Robot>,
    /// Component of each robot (same number = connected).
    component: Vec<u32>,
    now_ns: u64,
    bytes: BTreeMap<super::TrafficClass, u64>,
    /// The latest message sent on each key.
    last: BTreeMap<String, Vec<u8>>,
    /// Every frontier assignment published, with its sender's index.
    assignments: Vec<(usize, FrontierAssignment)>,
}

fn options(robot: u16) -> NodeOptions {
    let mut slam = SlamOptions::default();
    slam.local.submaps.num_range_data = 20;
    NodeOptions {
        robot: RobotId(robot),
        mission: MissionId::new("mesh-test").unwrap_or_else(|e| panic!("{e}")),
        may_be_master: true,
        receive_peer_scans: false,
        carries_relay: false,
        explore_at_start: true,
        steerable: true,
        teleop: TeleopLimits {
            max_speed_mps: 1.0,
            max_turn_radps: 1.0,
            max_horizon_ns: 1_000_000_000,
        },
        rates: Rates::default(),
        slam,
        seed: u64::from(robot),
        master_assignment: true,
    }
}

impl Mesh {
    fn new(n: u16) -> Self {
        Self::with_execution(n, MergeExecution::Inline)
    }

    fn with_execution(n: u16, execution: MergeExecution) -> Self {
        Self::with_options(n, execution, options)
    }

    fn with_options(
        n: u16,
        execution: MergeExecution,
        options: impl Fn(u16) -> NodeOptions,
    ) -> Self {
        let robots = (1..=n)
            .map(|r| {
                let mut node = RobotNode::new(options(r));
                node.set_merge_execution(execution);
                let master = MasterOptions {
                    max_matches: 64,
                    ..MasterOptions::default()
                };
                node.set_global_options(ReplicationOptions::default(), master);
                Robot {
                    node,
                    drive: SyntheticDrive::new(&SyntheticParams {
                        seed: 7,
                        robot_id: r,
                        room_width_m: 12.0,
                        room_height_m: 9.0,
                    }),
                    up: true,
                    mapping: true,
                }
            })
            .collect();
        let mut mesh = Self {
            robots,
            component: vec![0; usize::from(n)],
            now_ns: 0,
            bytes: BTreeMap::new(),
            last: BTreeMap::new(),
            assignments: Vec::new(),
        };
        mesh.set_components(&vec![0; usize::from(n)]);
        mesh
    }

    fn linked(&self, a: usize, b: usize) -> bool {
        self.robots[a].up && self.robots[b].up && self.component[a] == self.component[b]
    }

    /// Changes the partition and tells every node which liveliness tokens it now sees.
    fn set_components(&mut self, component: &[u32]) {
        self.component = component.to_vec();
        for a in 0..self.robots.len() {
            for b in 0..self.robots.len() {
                if a == b {
                    continue;
                }
                let alive = self.linked(a, b);
                let other = self.robots[b].node.me();
                let now = self.now_ns;
                self.robots[a].node.on_liveliness(now, other, alive);
            }
        }
    }

    fn kill(&mut self, i: usize) {
        self.robots[i].up = false;
        let c = self.component.clone();
        self.set_components(&c);
    }

    fn step(&mut self) {
        self.now_ns += STEP_NS;
        let now = self.now_ns;
        let mut sent: Vec<(usize, super::Outbound)> = Vec::new();
        for (i, r) in self.robots.iter_mut().enumerate() {
            if !r.up {
                continue;
            }
            if r.mapping {
                // The node's autonomy has no planner yet (it stands still); the
                // synthetic drive's own loop controller moves the robot instead.
                let _ = r.node.motion(now);
                r.drive
                    .step(now, Motion::Autonomous)
                    .unwrap_or_else(|e| panic!("drive: {e}"));
                let input = SensorInput {
                    odometry: r.drive.odometry(),
                    gyro: r.drive.gyro(),
                    scan: r.drive.take_scan().unwrap_or_else(|e| panic!("scan: {e}")),
                    ..SensorInput::default()
                };
                r.node.on_sensors(&input);
            }
            for o in r.node.poll(now) {
                sent.push((i, o));
            }
        }
        for (from, o) in sent {
            *self.bytes.entry(o.class).or_default() += o.bytes.len() as u64;
            self.last.insert(o.key.clone(), o.bytes.clone());
            if o.key.ends_with("/map/assignment") {
                let a = decode::<FrontierAssignment>(&o.bytes)
                    .unwrap_or_else(|e| panic!("assignment: {e}"));
                self.assignments.push((from, a.payload));
            }
            for to in 0..self.robots.len() {
                if to == from || !self.linked(from, to) {
                    continue;
                }
                let node = &mut self.robots[to].node;
                if node.subscriptions().iter().any(|s| matches(s, &o.key)) {
                    node.on_message(now, &o.key, &o.bytes)
                        .unwrap_or_else(|e| panic!("robot {} refused {}: {e}", to + 1, o.key));
                }
            }
        }
    }

    fn run_s(&mut self, seconds: u64) {
        for _ in 0..seconds * 1_000_000_000 / STEP_NS {
            self.step();
        }
    }

    fn held(&self, i: usize) -> BTreeSet<SubmapId> {
        self.robots[i]
            .node
            .replication()
            .held()
            .map(|(id, _)| *id)
            .collect()
    }
}

#[test]
fn key_matching_follows_zenoh_wildcards() {
    assert!(matches("a/*/c", "a/b/c"));
    assert!(!matches("a/*/c", "a/b/d/c"));
    assert!(matches("a/**", "a/b/d/c"));
    assert!(matches("a/**/c", "a/c"));
    assert!(!matches("a/b", "a/b/c"));
}

#[test]
fn partition_heal_converges_with_nothing_lost_or_duplicated() {
    let mut mesh = Mesh::new(3);
    mesh.run_s(10);
    assert_eq!(mesh.robots[0].node.role(), RobotRole::Master);
    // {1, 2} | {3} for 20 s while everyone keeps mapping.
    mesh.set_components(&[0, 0, 1]);
    mesh.run_s(20);
    assert_eq!(
        mesh.robots[2].node.role(),
        RobotRole::Master,
        "robot 3 leads its side"
    );
    assert_eq!(mesh.robots[1].node.election().master(), Some(RobotId(1)));
    let own: Vec<u64> = mesh
        .robots
        .iter()
        .map(|r| r.node.replication().counters().own_submaps)
        .collect();
    assert!(own.iter().all(|&n| n >= 6), "own sub-maps {own:?}");
    // Robot 3 lacks what 1 and 2 built during the partition, and the other way round.
    assert_ne!(mesh.held(0), mesh.held(2));
    // Heal; mapping stops so the final set is fixed.
    for r in &mut mesh.robots {
        r.mapping = false;
    }
    let expected: BTreeSet<SubmapId> = (0..3).flat_map(|i| mesh.held(i)).collect();
    let total_own: u64 = mesh
        .robots
        .iter()
        .map(|r| r.node.replication().counters().own_submaps)
        .sum();
    assert_eq!(
        expected.len() as u64,
        total_own,
        "every sub-map built is held somewhere"
    );
    let bytes_before: u64 = mesh.bytes.values().sum();
    let healed_ns = mesh.now_ns;
    mesh.set_components(&[0, 0, 0]);
    let mut all_held_ns = None;
    let mut agreed_ns = None;
    while mesh.now_ns < healed_ns + 120_000_000_000 {
        mesh.step();
        if all_held_ns.is_none() && (0..3).all(|i| mesh.held(i) == expected) {
            all_held_ns = Some(mesh.now_ns);
        }
        let versions: Vec<_> = mesh.robots.iter().map(|r| r.node.map_version()).collect();
        let master = &mesh.robots[0].node;
        let done = master
            .global_map()
            .merger()
            .is_some_and(|m| m.pending_pairs() == 0 && m.stats().submaps == expected.len());
        if all_held_ns.is_some()
            && done
            && versions[0].is_some()
            && versions.iter().all(|v| *v == versions[0])
        {
            agreed_ns = Some(mesh.now_ns);
            break;
        }
    }
    let all_held_ns =
        all_held_ns.unwrap_or_else(|| panic!("sub-maps not replicated within 120 s of healing"));
    let agreed_ns = agreed_ns.unwrap_or_else(|| panic!("no agreement within 120 s of healing"));
    let moved: u64 = mesh.bytes.values().sum::<u64>() - bytes_before;
    eprintln!(
        "partition test: {} sub-maps; all held {:.1} s after healing; same final digest on all {:.1} s after that; {} bytes sent since healing; bytes per class {:?}",
        expected.len(),
        (all_held_ns - healed_ns) as f64 * 1e-9,
        (agreed_ns - all_held_ns) as f64 * 1e-9,
        moved,
        mesh.bytes
    );
    assert!(
        agreed_ns - all_held_ns <= 10_000_000_000,
        "agreement {:.1} s after the last sub-map arrived",
        (agreed_ns - all_held_ns) as f64 * 1e-9
    );
    for (i, r) in mesh.robots.iter().enumerate() {
        let c = r.node.replication().counters();
        assert_eq!(c.conflicting_submaps, 0, "robot {}", i + 1);
        assert_eq!(r.node.replication().len(), expected.len());
        assert_eq!(r.node.role() == RobotRole::Master, i == 0);
    }
}

#[test]
fn master_killed_new_master_within_3_s_and_the_version_goes_on() {
    let mut mesh = Mesh::new(3);
    mesh.run_s(20);
    assert_eq!(mesh.robots[0].node.role(), RobotRole::Master);
    let before = mesh.robots[1]
        .node
        .map_version()
        .unwrap_or_else(|| panic!("robot 2 adopted no version in 20 s"));
    let killed_ns = mesh.now_ns;
    mesh.kill(0);
    let mut new_master_ns = None;
    while mesh.now_ns < killed_ns + 10_000_000_000 {
        mesh.step();
        let both = mesh.robots[1].node.role() == RobotRole::Master
            && mesh.robots[2].node.election().master() == Some(RobotId(2));
        let adopted = mesh.robots[2]
            .node
            .global_map()
            .summary()
            .is_some_and(|s| s.master == RobotId(2));
        if both && adopted {
            new_master_ns = Some(mesh.now_ns);
            break;
        }
    }
    let new_master_ns = new_master_ns.unwrap_or_else(|| panic!("no new master within 10 s"));
    let after = mesh.robots[2]
        .node
        .map_version()
        .unwrap_or_else(|| panic!("no version"));
    eprintln!(
        "failover: new master's summary adopted {:.1} s after the kill; version {} -> {}",
        (new_master_ns - killed_ns) as f64 * 1e-9,
        before.version,
        after.version
    );
    assert!(new_master_ns - killed_ns <= 3_000_000_000);
    assert!(after.version > before.version, "{before:?} -> {after:?}");
    // The map goes on: robots 2 and 3 keep adding sub-maps to the new master's map.
    let n0 = mesh.robots[1]
        .node
        .global_map()
        .merger()
        .map_or(0, |m| m.stats().submaps);
    mesh.run_s(10);
    let n1 = mesh.robots[1]
        .node
        .global_map()
        .merger()
        .map_or(0, |m| m.stats().submaps);
    assert!(n1 > n0, "{n0} -> {n1} sub-maps in the new master's merge");
}

/// Steps until `done` holds, at most `seconds` of simulated time; whether it held.
fn step_until(mesh: &mut Mesh, seconds: u64, mut done: impl FnMut(&Mesh) -> bool) -> bool {
    let until = mesh.now_ns + seconds * 1_000_000_000;
    while mesh.now_ns < until {
        mesh.step();
        if done(mesh) {
            return true;
        }
    }
    false
}

/// Every node holds `Some` version and all hold the same.
fn agreed(mesh: &Mesh) -> Option<meshslam_wire::MapVersion> {
    let v = mesh.robots[0].node.map_version()?;
    mesh.robots
        .iter()
        .all(|r| r.node.map_version().is_some_and(|w| w.digest == v.digest))
        .then_some(v)
}

/// Maps for `seconds`, stops mapping, then steps until the master has fed every held
/// sub-map, tried every pair and everyone holds its digest (at most `wall` of wall-clock
/// time: with the merge on its thread, simulated time runs ahead of the merge).
fn settled_digest(mut mesh: Mesh, seconds: u64, wall: std::time::Duration) -> [u8; 32] {
    mesh.run_s(seconds);
    for r in &mut mesh.robots {
        r.mapping = false;
    }
    let deadline = std::time::Instant::now() + wall;
    while std::time::Instant::now() < deadline {
        mesh.step();
        let held = mesh.held(0).len();
        let merged = mesh.robots[0]
            .node
            .global_map()
            .merger()
            .is_some_and(|g| g.pending_pairs() == 0 && g.stats().submaps == held);
        if let (true, Some(v)) = (merged, agreed(&mesh))
            && mesh.robots[0]
                .node
                .global_map()
                .merger()
                .is_some_and(|g| g.version().digest == v.digest)
        {
            return v.digest;
        }
    }
    panic!("the global map did not settle within {wall:?}");
}

#[test]
fn a_merge_on_its_own_thread_reaches_the_digest_of_the_inline_merge() {
    let wall = std::time::Duration::from_secs(300);
    let inline = settled_digest(Mesh::with_execution(3, MergeExecution::Inline), 20, wall);
    let background = settled_digest(
        Mesh::with_execution(3, MergeExecution::Background),
        20,
        wall,
    );
    assert_eq!(inline, background);
}

#[test]
fn an_operator_reject_changes_version_and_digest_and_a_restore_returns_to_the_digest() {
    use meshslam_wire::{
        ConstraintDecision, ConstraintList, ConstraintStatus, Envelope, NodeId, decode, encode,
        keys,
    };
    let mut mesh = Mesh::new(3);
    mesh.run_s(20);
    for r in &mut mesh.robots {
        r.mapping = false;
    }
    // Settled: the master tried every pair of the final set, and everyone holds its digest.
    let settled = step_until(&mut mesh, 60, |m| {
        m.robots[0]
            .node
            .global_map()
            .merger()
            .is_some_and(|g| g.pending_pairs() == 0)
            && agreed(m).is_some()
    });
    assert!(settled, "no settled global map within 60 s");
    step_until(&mut mesh, 3, |_| false);
    let before = agreed(&mesh).unwrap_or_else(|| panic!("nodes disagree"));
    let mission = mesh.robots[0].node.options().mission.clone();
    let list_key = keys::constraint_list(&mission);
    let list = |mesh: &Mesh| -> ConstraintList {
        let bytes = mesh
            .last
            .get(&list_key)
            .unwrap_or_else(|| panic!("no constraint list published"));
        decode::<ConstraintList>(bytes)
            .unwrap_or_else(|e| panic!("{e}"))
            .payload
    };
    let listed = list(&mesh);
    assert_eq!(listed.version, before, "the list is of the current version");
    assert_eq!(listed.master, RobotId(1));
    let target = *listed
        .constraints
        .iter()
        .find(|c| c.status == ConstraintStatus::Accepted)
        .unwrap_or_else(|| panic!("no accepted inter-robot constraint: {listed:?}"));
    // The console's decision, as it arrives from the mesh, at every node.
    let mut seq = 0;
    let mut decide = |mesh: &mut Mesh, reject: bool| {
        let env = Envelope::new(
            NodeId::Console(1),
            seq,
            mesh.now_ns,
            ConstraintDecision {
                a: target.a,
                b: target.b,
                reject,
            },
        );
        seq += 1;
        let bytes = encode(&env).unwrap_or_else(|e| panic!("{e}"));
        let key = keys::constraint_decision(&mission);
        let now = mesh.now_ns;
        for r in &mut mesh.robots {
            r.node
                .on_message(now, &key, &bytes)
                .unwrap_or_else(|e| panic!("decision refused: {e}"));
        }
    };
    decide(&mut mesh, true);
    let rejected = step_until(&mut mesh, 10, |m| {
        agreed(m).is_some_and(|v| v.digest != before.digest)
    });
    assert!(
        rejected,
        "the reject did not change the agreed digest within 10 s"
    );
    let after_reject = agreed(&mesh).unwrap_or_else(|| panic!("nodes disagree"));
    assert!(after_reject.version > before.version);
    let status = |l: &ConstraintList| {
        l.constraints
            .iter()
            .find(|c| (c.a, c.b) == (target.a, target.b))
            .map(|c| c.status)
    };
    step_until(&mut mesh, 3, |_| false);
    let l = list(&mesh);
    assert_eq!(l.version, after_reject);
    assert_eq!(status(&l), Some(ConstraintStatus::RejectedByOperator));
    assert_eq!(agreed(&mesh), Some(after_reject), "the reject is stable");

    decide(&mut mesh, false);
    let restored = step_until(&mut mesh, 10, |m| {
        agreed(m).is_some_and(|v| v.digest == before.digest)
    });
    assert!(
        restored,
        "the restore did not return to the digest within 10 s"
    );
    let after_restore = agreed(&mesh).unwrap_or_else(|| panic!("nodes disagree"));
    assert!(after_restore.version > after_reject.version);
    step_until(&mut mesh, 3, |_| false);
    assert_eq!(status(&list(&mesh)), Some(ConstraintStatus::Accepted));
    eprintln!(
        "merge review: {} inter-robot constraints; reject r{}s{}-r{}s{}: version {} -> {}, restore -> {} (digest back to {})",
        listed.total,
        target.a.robot.0,
        target.a.seq,
        target.b.robot.0,
        target.b.seq,
        before.version,
        after_reject.version,
        after_restore.version,
        before
            .digest
            .iter()
            .take(4)
            .map(|b| format!("{b:02x}"))
            .collect::<String>()
    );
}

/// Goal sources of the three robots at the current step.
fn sources(mesh: &Mesh) -> Vec<GoalSource> {
    mesh.robots
        .iter()
        .map(|r| r.node.autonomy().goal_source())
        .collect()
}

#[test]
fn master_assigns_distinct_frontiers_and_a_cut_off_robot_explores_alone() {
    let mut mesh = Mesh::new(3);
    // Until robot 1, the master, has placed all three robots in its global frame.
    while mesh.robots[0]
        .node
        .global_map()
        .summary()
        .is_none_or(|s| s.robots.len() < 3)
    {
        assert!(
            mesh.now_ns < 90_000_000_000,
            "robots not placed within 90 s"
        );
        mesh.step();
    }
    eprintln!(
        "assignment test: all placed at {:.1} s",
        mesh.now_ns as f64 * 1e-9
    );
    // Connected: rounds flow from the master and every robot drives to its assigned goal.
    let start = mesh.assignments.len();
    let mut followed = [false; 3];
    let until = mesh.now_ns + 20_000_000_000;
    while mesh.now_ns < until {
        mesh.step();
        for (i, s) in sources(&mesh).iter().enumerate() {
            followed[i] |= *s == GoalSource::MasterAssigned;
        }
    }
    let rounds = &mesh.assignments[start..];
    assert!(rounds.len() >= 5, "{} rounds in 20 s", rounds.len());
    let mut goals_seen = 0;
    for (from, a) in rounds {
        assert_eq!(
            (*from, a.master),
            (0, RobotId(1)),
            "only the master assigns"
        );
        assert!(a.unplaced.is_empty(), "{a:?}");
        // Two robots never get the same frontier: goals, taken back into the global
        // frame with the master's placements, are apart unless flagged shared (more
        // robots than reachable frontiers).
        let master = &mesh.robots[0].node;
        let global: Vec<(f64, f64, bool)> = a
            .goals
            .iter()
            .map(|g| {
                let placement = master
                    .global_map()
                    .global_from_local(g.robot)
                    .unwrap_or_else(|| panic!("{:?} not placed", g.robot));
                let (x, y) = placement.transform_point(f64::from(g.x_m), f64::from(g.y_m));
                (x, y, g.shared)
            })
            .collect();
        for (k, p) in global.iter().enumerate() {
            for q in &global[k + 1..] {
                let apart = (p.0 - q.0).hypot(p.1 - q.1) > 0.2;
                assert!(apart || (p.2 && q.2), "round {}: {a:?}", a.round);
            }
        }
        goals_seen += a.goals.len();
    }
    let n_rounds = rounds.len();
    assert!(
        goals_seen >= 2 * n_rounds,
        "{goals_seen} goals in {n_rounds} rounds"
    );
    assert_eq!(followed, [true; 3], "every robot drove to an assigned goal");
    // Robot 3 cut off: it leads its own side alone, ignores robot 1's old round and goes
    // on exploring with goals of its own.
    let taken_before = mesh.robots[2].node.autonomy().counters().assignments_in;
    let plans_before = mesh.robots[2].node.autonomy().counters().plans;
    mesh.set_components(&[0, 0, 1]);
    let mut self_chosen = false;
    let until = mesh.now_ns + 15_000_000_000;
    while mesh.now_ns < until {
        mesh.step();
        let a = mesh.robots[2].node.autonomy();
        if mesh.now_ns + 5_000_000_000 >= until {
            // Its own goals, or its own map explored: never the old round's.
            assert_ne!(a.goal_source(), GoalSource::MasterAssigned);
            self_chosen |= a.goal_source() == GoalSource::SelfChosen
                || a.state() == super::autonomy::AutonomyState::Explored;
        }
    }
    let c = mesh.robots[2].node.autonomy().counters();
    assert_eq!(mesh.robots[2].node.role(), RobotRole::Master);
    assert!(
        self_chosen,
        "robot 3 chose its own goals (or finished its own map) while cut off"
    );
    assert!(
        c.plans > plans_before + 3,
        "{plans_before} -> {} plans",
        c.plans
    );
    assert_eq!(
        c.assignments_in, taken_before,
        "robot 3 took no assignment alone"
    );
    assert!(
        mesh.assignments[start + n_rounds..]
            .iter()
            .all(|(from, _)| *from == 0),
        "a lone master does not assign itself"
    );
    // Heal: robot 1 is master again and robot 3 takes its assignments again.
    mesh.set_components(&[0, 0, 0]);
    let healed_ns = mesh.now_ns;
    let mut back = None;
    while mesh.now_ns < healed_ns + 20_000_000_000 {
        mesh.step();
        let r3 = &mesh.robots[2].node;
        if r3.election().master() == Some(RobotId(1))
            && r3.autonomy().counters().assignments_in > taken_before
        {
            back = Some(mesh.now_ns);
            break;
        }
    }
    let back = back.unwrap_or_else(|| {
        panic!(
            "robot 3 not back on assignments 20 s after the heal: {:?}; last rounds {:?}",
            mesh.robots[2].node.autonomy().counters(),
            mesh.assignments.last()
        )
    });
    eprintln!(
        "assignment test: {} rounds in 20 s connected; robot 3 back on assignments {:.1} s after the heal; counters {:?}",
        n_rounds,
        (back - healed_ns) as f64 * 1e-9,
        mesh.robots
            .iter()
            .map(|r| r.node.autonomy().counters())
            .collect::<Vec<_>>()
    );
}

/// What a console on the mesh sends, stamped now: delivered to every running robot
/// subscribed to `key`.
fn console_send<P: meshslam_wire::Message>(mesh: &mut Mesh, key: &str, payload: P) {
    let now = mesh.now_ns;
    let bytes = meshslam_wire::encode(&meshslam_wire::Envelope::new(
        meshslam_wire::NodeId::Console(0),
        0,
        now,
        payload,
    ))
    .unwrap_or_else(|e| panic!("encode: {e}"));
    for r in mesh.robots.iter_mut().filter(|r| r.up) {
        if r.node.subscriptions().iter().any(|s| matches(s, key)) {
            r.node
                .on_message(now, key, &bytes)
                .unwrap_or_else(|e| panic!("{key}: {e}"));
        }
    }
}

/// The robots (indices) that took goal mark `id` from the master's split.
fn takers(mesh: &Mesh, id: u32) -> Vec<usize> {
    (0..mesh.robots.len())
        .filter(|&i| mesh.robots[i].node.marks().assigned_any() == Some(id))
        .collect()
}

/// Steps until exactly one robot took mark `id` and reports `GoingTo` (at most
/// `seconds`), checking at every step that never two robots hold it.
fn wait_for_taker(mesh: &mut Mesh, id: u32, seconds: u64) -> Option<usize> {
    let until = mesh.now_ns + seconds * 1_000_000_000;
    while mesh.now_ns < until {
        mesh.step();
        let t = takers(mesh, id);
        assert!(t.len() <= 1, "mark {id} taken by robots {t:?}");
        if let [i] = t[..]
            && mesh.robots[i].node.mode(mesh.now_ns) == meshslam_wire::Mode::GoingTo
        {
            return Some(i);
        }
    }
    None
}

#[test]
fn a_goal_for_any_robot_is_taken_by_exactly_one_robot_and_passed_on_when_it_pauses() {
    any_goal_hand_out(true);
}

/// The shipped default: no frontier assignment (robots explore alone), but the master
/// still hands out the operator's goals for any robot.
#[test]
fn goals_for_any_robot_are_handed_out_without_the_frontier_assignment() {
    any_goal_hand_out(false);
}

/// A goal for any robot with three robots, the master's frontier assignment on or off:
/// taken by one robot, kept while it goes, passed on when it pauses and at once when an
/// operator's go-to sends the next taker elsewhere, dropped when removed.
fn any_goal_hand_out(master_assignment: bool) {
    use meshslam_slam::explore::RobotMode;
    use meshslam_wire::{Command, Frame, MapMark, MarkKind, Mode, keys};

    let mut mesh = Mesh::with_options(3, MergeExecution::Inline, |r| NodeOptions {
        master_assignment,
        ..options(r)
    });
    while mesh.robots[0]
        .node
        .global_map()
        .summary()
        .is_none_or(|s| s.robots.len() < 3)
    {
        assert!(
            mesh.now_ns < 90_000_000_000,
            "robots not placed within 90 s"
        );
        mesh.step();
    }
    // The operator's goal for any robot, where robot 2 stands now (free on the map).
    let master = &mesh.robots[0].node;
    let at = master
        .global_map()
        .global_from_local(RobotId(2))
        .unwrap_or_else(|| panic!("robot 2 not placed"))
        * mesh.robots[1].node.local_from_robot();
    let mut mark = MapMark {
        id: 0x0010_0001,
        kind: MarkKind::Goal,
        #[allow(clippy::cast_possible_truncation)]
        x_m: at.x_m as f32,
        #[allow(clippy::cast_possible_truncation)]
        y_m: at.y_m as f32,
        radius_m: 0.0,
        frame: Frame::Global,
        for_robot: None,
        label: "search here".into(),
        removed: false,
    };
    let m = mesh.robots[0].node.options().mission.clone();
    let key = keys::mark(&m, mark.id);
    let start = mesh.assignments.len();
    console_send(&mut mesh, &key, mark.clone());
    let placed_ns = mesh.now_ns;
    let taker = wait_for_taker(&mut mesh, mark.id, 10).unwrap_or_else(|| {
        panic!(
            "nobody took the goal within 10 s; rounds since: {:?}",
            &mesh.assignments[start..]
        )
    });
    eprintln!(
        "any-robot goal: robot {} took it {:.1} s after it was placed",
        taker + 1,
        (mesh.now_ns - placed_ns) as f64 * 1e-9
    );
    // Toward the mark: its go-to point is the mark in the taker's local frame.
    let node = &mesh.robots[taker].node;
    let placement = node
        .global_from_local()
        .unwrap_or_else(|| panic!("taker not placed"));
    let (lx, ly) = placement
        .inverse()
        .transform_point(f64::from(mark.x_m), f64::from(mark.y_m));
    match node.autonomy().mode() {
        RobotMode::GoTo { x_m, y_m } => assert!(
            (x_m - lx).hypot(y_m - ly) < 0.05,
            "going to ({x_m}, {y_m}), the mark is at ({lx}, {ly})"
        ),
        other => panic!("taker's autonomy in {other:?}"),
    }
    // Stable: rounds go on, the same robot keeps it, the others keep exploring frontiers.
    let settled = mesh.assignments.len();
    let until = mesh.now_ns + 15_000_000_000;
    while mesh.now_ns < until {
        mesh.step();
        assert_eq!(takers(&mesh, mark.id), vec![taker]);
        assert_eq!(mesh.robots[taker].node.mode(mesh.now_ns), Mode::GoingTo);
    }
    let rounds = &mesh.assignments[settled..];
    assert!(rounds.len() >= 4, "{} rounds in 15 s", rounds.len());
    for (_, a) in rounds {
        assert_eq!(
            a.taker_of(mark.id),
            Some(RobotId(u16::try_from(taker + 1).unwrap_or(0))),
            "round {}: {a:?}",
            a.round
        );
    }
    assert_eq!(
        rounds
            .iter()
            .any(|(_, a)| a.goals.iter().any(|g| g.is_frontier())),
        master_assignment,
        "the others split the frontiers exactly when the frontier assignment is on"
    );
    for (i, r) in mesh.robots.iter().enumerate() {
        if i != taker {
            assert_eq!(r.node.mode(mesh.now_ns), Mode::Exploring, "robot {}", i + 1);
        }
    }
    // The taker paused by the operator leaves the split: exactly one other robot takes it.
    let id_of = |i: usize| RobotId(u16::try_from(i + 1).unwrap_or(0));
    let cmd_key = keys::robot(&m, id_of(taker), keys::Topic::Cmd);
    let pause = Command::Mission(meshslam_wire::MissionCommand::Pause);
    console_send(&mut mesh, &cmd_key, pause);
    assert_eq!(mesh.robots[taker].node.mode(mesh.now_ns), Mode::Paused);
    let paused_ns = mesh.now_ns;
    let second = wait_for_taker(&mut mesh, mark.id, 10)
        .unwrap_or_else(|| panic!("nobody took the goal within 10 s of the pause"));
    assert_ne!(second, taker);
    assert_eq!(mesh.robots[taker].node.mode(mesh.now_ns), Mode::Paused);
    eprintln!(
        "any-robot goal: robot {} paused, robot {} took it {:.1} s later; master counters {:?}",
        taker + 1,
        second + 1,
        (mesh.now_ns - paused_ns) as f64 * 1e-9,
        mesh.robots[0].node.assigner().counters()
    );
    // An operator's go-to sends the second taker elsewhere: its status names no goal
    // mark, so the master passes the goal on at the next round (no grace to wait out),
    // to the one robot left.
    let goto = Command::Mission(meshslam_wire::MissionCommand::GoTo { x_m: 0.0, y_m: 0.0 });
    console_send(
        &mut mesh,
        &keys::robot(&m, id_of(second), keys::Topic::Cmd),
        goto,
    );
    assert_eq!(mesh.robots[second].node.mode(mesh.now_ns), Mode::GoingTo);
    assert_eq!(mesh.robots[second].node.goal_mark(mesh.now_ns), None);
    let sent_ns = mesh.now_ns;
    let third = wait_for_taker(&mut mesh, mark.id, 5)
        .unwrap_or_else(|| panic!("nobody took the goal within 5 s of the go-to"));
    assert!(third != taker && third != second, "robot {}", third + 1);
    assert_eq!(
        mesh.robots[third].node.goal_mark(mesh.now_ns),
        Some(mark.id)
    );
    eprintln!(
        "any-robot goal: robot {} sent elsewhere, robot {} took it {:.1} s later",
        second + 1,
        third + 1,
        (mesh.now_ns - sent_ns) as f64 * 1e-9
    );
    let second = third;
    // Removed: its taker goes back to exploring and no round hands it out any more.
    mark.removed = true;
    console_send(&mut mesh, &key, mark.clone());
    assert_eq!(mesh.robots[second].node.mode(mesh.now_ns), Mode::Exploring);
    let removed_at = mesh.assignments.len();
    mesh.run_s(6);
    assert!(takers(&mesh, mark.id).is_empty());
    assert!(
        mesh.assignments[removed_at..]
            .iter()
            .all(|(_, a)| a.taker_of(mark.id).is_none())
    );
    assert_eq!(mesh.robots[second].node.mode(mesh.now_ns), Mode::Exploring);
}
