//! The robot's logic without I/O (sans-IO core): sensor inputs, mesh messages and
//! liveliness changes go in; messages for the mesh and the wheel command come out. It
//! reads no clock (every call takes `now_ns`) and no unseeded randomness, so the Zenoh
//! runner and the simulator's lockstep mission drive the very same code, and a lockstep
//! run is reproducible byte for byte.
//!
//! - [`mapping`]: local SLAM on the robot's own sensors (pose in the local frame,
//!   finished sub-maps).
//! - [`outbox`]: per-key sequence numbers and the one `encode` of everything sent.
//! - [`autonomy`]: what the robot does when nobody teleoperates it (exploration).
//! - [`assignment`]: while master, the frontier task split over the global map.
//! - [`marks`]: the operator's map marks; danger zones become the planner's keep-out discs,
//!   home and dock marks where returning home goes, a goal mark for this robot (or one for
//!   any robot the master's split handed to it) a go-to.
//!
//! Replication, master election and the global map plug in here too (see
//! ARCHITECTURE.md).

pub mod assignment;
pub mod autonomy;
pub mod election;
pub mod mapping;
pub mod marks;
pub mod master;
pub mod merge_job;
pub mod merge_worker;
pub mod objects;
pub mod outbox;
pub mod replication;

use std::collections::{BTreeMap, BTreeSet};

use meshslam_slam::Pose2;
use meshslam_slam::explore::RobotMode;
use meshslam_slam::options::SlamOptions;
use meshslam_slam::sensor::{GyroInput, LaserScanInput, SonarInput};
use meshslam_wire::keys::{self, ParsedKey, Topic};
use meshslam_wire::msg::status::MAX_LINK_SUMMARIES;
use meshslam_wire::{
    AnyMessage, CameraBlob, Command, Frame, FrontierAssignment, Gyro, LinkSummary, MapVersion,
    MissionCommand, MissionId, Mode, NodeId, Odometry, PoseEstimate, RobotId, RobotRole, Status,
    WireError, decode_any,
};

use crate::command::{CommandState, Rejected, TeleopLimits};
use crate::config::Rates;
use crate::drive::{Motion, OdometrySample};
use assignment::{AnyGoal, Assigner, AssignmentOptions, Candidate};
use autonomy::{Autonomy, AutonomyOptions};
use election::Election;
use mapping::Mapping;
use marks::{GoalChange, MarkOptions, MarkRejected, Marks};
use master::{GlobalMap, MasterOptions};
use objects::{CameraModel, ObjectOptions, Objects};
use outbox::{Outbox, Schedule};
use replication::{Replication, ReplicationOptions};

/// How urgent an outbound message is. The runner maps classes to Zenoh priorities and the
/// bandwidth budget drops from the bottom: control > pose > sub-maps > raw sensor data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum TrafficClass {
    /// Commands, alerts, status, map version: small and never dropped by the budget.
    Control,
    /// Pose estimates.
    Pose,
    /// Sub-maps, replication and global-map traffic: must arrive eventually.
    Submap,
    /// Raw scans, odometry, gyro: superseded by the next sample, first to go.
    Sensor,
}

/// One message for the mesh: a key made by `meshslam_wire::keys` and an encoded envelope.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outbound {
    pub key: String,
    pub bytes: Vec<u8>,
    pub class: TrafficClass,
}

/// What one robot is and how it behaves.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    pub robot: RobotId,
    pub mission: MissionId,
    pub may_be_master: bool,
    /// Subscribe to every robot's raw scans and odometry.
    pub receive_peer_scans: bool,
    pub carries_relay: bool,
    pub explore_at_start: bool,
    /// Whether the robot obeys motion (false for a log replay).
    pub steerable: bool,
    pub teleop: TeleopLimits,
    pub rates: Rates,
    pub slam: SlamOptions,
    /// Seed of everything random in the node (the particle filter).
    pub seed: u64,
    /// Take part in the master's frontier assignment (as master: compute and publish it;
    /// as follower: follow it while fresh). False: every robot splits the tasks alone.
    pub master_assignment: bool,
}

impl NodeOptions {
    /// The node an agent configuration describes, with the shipped SLAM defaults.
    pub fn from_config(
        config: &crate::config::AgentConfig,
        steerable: bool,
    ) -> Result<Self, meshslam_relay::error::ConfigError> {
        Ok(Self {
            robot: RobotId(config.robot_id),
            mission: meshslam_relay::config::check_mission(&config.mission)?,
            may_be_master: config.may_be_master,
            receive_peer_scans: config.receive_peer_scans,
            carries_relay: config.carries_relay,
            explore_at_start: config.explore_at_start,
            steerable,
            teleop: TeleopLimits {
                max_speed_mps: config.teleop.max_speed_mps,
                max_turn_radps: config.teleop.max_turn_radps,
                max_horizon_ns: config.teleop.max_horizon_ms.saturating_mul(1_000_000),
            },
            rates: config.rates,
            slam: SlamOptions::default(),
            seed: config.drive.seed ^ u64::from(config.robot_id).rotate_left(32),
            master_assignment: config.autonomy.master_assignment,
        })
    }
}

/// Everything the robot's sensors produced since the last call (one simulator tick, one
/// driver step). Stamps are on the robot's clock.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorInput {
    pub odometry: Option<OdometrySample>,
    pub gyro: Option<GyroInput>,
    pub scan: Option<LaserScanInput>,
    pub sonar: Option<SonarInput>,
    /// Camera blobs of objects of interest.
    pub blobs: Vec<CameraBlob>,
    /// Battery charge from the robot, 0..=100 %, when it has a battery sensor.
    pub battery_pct: Option<f32>,
    /// A new report of the mesh radio's links, when its driver gave one (see
    /// [`RobotNode::set_radio_links`]); `None` keeps the last report.
    pub radio_links: Option<Vec<LinkSummary>>,
}

/// Why a mesh message was not taken.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{key}: {source}")]
    Wire {
        key: String,
        #[source]
        source: WireError,
    },
    #[error("{key}: carries {got:?}, the key says {want:?}")]
    KindMismatch {
        key: String,
        got: meshslam_wire::MessageKind,
        want: Option<meshslam_wire::MessageKind>,
    },
    #[error("{key}: from another mission")]
    OtherMission { key: String },
    #[error("{key}: our own message came back")]
    Own { key: String },
    #[error("{key}: {why}")]
    Mark {
        key: String,
        #[source]
        why: MarkRejected,
    },
}

/// What the node knows of another node.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PeerInfo {
    pub alive: bool,
    pub last_heard_ns: Option<u64>,
    pub last_pose: Option<PoseEstimate>,
    pub last_status: Option<Status>,
}

/// Counters a caller may report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeCounters {
    pub scans_in: u64,
    pub messages_in: u64,
    pub messages_rejected: u64,
    pub commands_applied: u64,
    pub commands_rejected: u64,
    pub messages_out: u64,
    pub bytes_out: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct RobotNode {
    options: NodeOptions,
    me: NodeId,
    commands: CommandState,
    mapping: Mapping,
    autonomy: Autonomy,
    objects: Objects,
    marks: Marks,
    outbox: Outbox,
    schedule: Schedule,
    peers: BTreeMap<NodeId, PeerInfo>,
    latest_odometry: Option<OdometrySample>,
    latest_gyro: Option<GyroInput>,
    pending_scan: Option<LaserScanInput>,
    battery_pct: f32,
    /// The radio's current neighbours, as its driver (or the simulator) reports them.
    radio_links: Vec<LinkSummary>,
    counters: NodeCounters,
    replication: Replication,
    election: Election,
    global: GlobalMap,
    assigner: Assigner,
    /// Own sub-maps' wire seq = base + local SLAM index (base: after what the store held).
    own_seq_base: Option<u32>,
    /// The store and cache bound, until local SLAM gets them ([`Self::attach_own_grids`]).
    own_grids_archive: Option<(std::sync::Arc<dyn replication::SubmapArchive>, u64)>,
    /// Next local SLAM sub-map index to hand to replication.
    own_next_index: u32,
}

impl RobotNode {
    pub fn new(options: NodeOptions) -> Self {
        let commands =
            CommandState::new(options.teleop, options.steerable, options.explore_at_start);
        let me = NodeId::Robot(options.robot);
        Self {
            mapping: Mapping::new(options.slam.clone(), options.seed),
            autonomy: Autonomy::new(AutonomyOptions {
                master_assignment: options.master_assignment,
                ..AutonomyOptions::default()
            }),
            assigner: Assigner::new(AssignmentOptions {
                frontiers: options.master_assignment,
                ..AssignmentOptions::default()
            }),
            objects: Objects::new(options.robot, ObjectOptions::default()),
            marks: Marks::new(options.robot, MarkOptions::default()),
            outbox: Outbox::new(me),
            schedule: Schedule::new(&options.rates),
            commands,
            me,
            peers: BTreeMap::new(),
            latest_odometry: None,
            latest_gyro: None,
            pending_scan: None,
            battery_pct: 100.0,
            radio_links: Vec::new(),
            counters: NodeCounters::default(),
            replication: Replication::new(options.robot, ReplicationOptions::default()),
            election: Election::new(options.robot, options.may_be_master),
            global: GlobalMap::new(options.robot, MasterOptions::default()),
            own_seq_base: None,
            own_grids_archive: None,
            own_next_index: 0,
            options,
        }
    }

    pub fn options(&self) -> &NodeOptions {
        &self.options
    }

    pub fn robot(&self) -> RobotId {
        self.options.robot
    }

    pub fn me(&self) -> NodeId {
        self.me
    }

    pub fn mapping(&self) -> &Mapping {
        &self.mapping
    }

    /// The exploration state (plans, path, counters).
    pub fn autonomy(&self) -> &Autonomy {
        &self.autonomy
    }

    /// Objects of interest: this robot's own, and the master's registry.
    pub fn objects(&self) -> &Objects {
        &self.objects
    }

    /// The operator's map marks this robot holds (danger zones, goals, docks, home).
    pub fn marks(&self) -> &Marks {
        &self.marks
    }

    /// The camera that produces [`SensorInput::blobs`]; without one blobs are ignored.
    pub fn set_camera(&mut self, camera: CameraModel) {
        self.objects.set_camera(camera);
    }

    pub fn peers(&self) -> &BTreeMap<NodeId, PeerInfo> {
        &self.peers
    }

    pub fn counters(&self) -> NodeCounters {
        self.counters
    }

    /// The key expressions the runner subscribes to on the mesh for this node.
    pub fn subscriptions(&self) -> Vec<String> {
        let m = &self.options.mission;
        let mut subs = vec![
            keys::robot(m, self.options.robot, Topic::Cmd),
            keys::all_robots(m, Topic::Pose),
            keys::all_robots(m, Topic::Status),
            keys::all_submaps(m),
            keys::all_submap_indexes(m),
            keys::submap_request(m, self.options.robot),
            keys::global_map(m),
            keys::constraint_decision(m),
            keys::frontier_assignment(m),
            keys::all_marks(m),
        ];
        if self.options.may_be_master {
            subs.push(keys::all_ooi(m));
        }
        if self.options.receive_peer_scans {
            subs.extend([
                keys::all_robots(m, Topic::Scan),
                keys::all_robots(m, Topic::Odom),
            ]);
        }
        subs
    }

    /// What the robot's radio reports of its links (peer, RSSI, loss, up): sent in the
    /// next `Status` (at most [`MAX_LINK_SUMMARIES`], strongest first), so the console can
    /// show the mesh topology. Links whose numbers are not finite are left out.
    pub fn set_radio_links(&mut self, mut links: Vec<LinkSummary>) {
        links.retain(|l| l.rssi_dbm.is_finite() && l.loss.is_finite());
        for l in &mut links {
            l.loss = l.loss.clamp(0.0, 1.0);
        }
        links.sort_by(|a, b| b.rssi_dbm.total_cmp(&a.rssi_dbm));
        links.truncate(MAX_LINK_SUMMARIES);
        self.radio_links = links;
    }

    /// Feeds what the sensors produced. Scans go through local SLAM.
    pub fn on_sensors(&mut self, input: &SensorInput) {
        if let Some(links) = &input.radio_links {
            self.set_radio_links(links.clone());
        }
        if let Some(odom) = input.odometry {
            self.mapping.add_odometry(&odom.odometry);
            self.latest_odometry = Some(odom);
        }
        if let Some(gyro) = input.gyro {
            self.mapping.add_gyro(&gyro);
            self.latest_gyro = Some(gyro);
        }
        if let Some(sonar) = &input.sonar {
            self.mapping.add_sonar(sonar);
        }
        if let Some(scan) = &input.scan {
            self.counters.scans_in += 1;
            self.mapping.add_scan(scan);
            self.pending_scan = Some(scan.clone());
            self.collect_own_submaps();
        }
        if !input.blobs.is_empty() {
            let stamp_ns = input
                .odometry
                .map(|o| o.odometry.stamp_ns)
                .or(input.scan.as_ref().map(|s| s.stamp_ns))
                .unwrap_or(0);
            let covariance = self
                .mapping
                .pose_estimate(Frame::Local)
                .map_or([0.0; 6], |p| p.covariance);
            self.objects.on_blobs(
                stamp_ns,
                &input.blobs,
                &self.mapping.local_from_robot(),
                covariance,
            );
        }
        if let Some(b) = input.battery_pct {
            self.battery_pct = b.clamp(0.0, 100.0);
        }
    }

    /// Liveliness of another node appeared (`alive`) or vanished.
    pub fn on_liveliness(&mut self, now_ns: u64, node: NodeId, alive: bool) {
        if node == self.me {
            return;
        }
        tracing::debug!(me = %self.options.robot, %node, alive, "liveliness");
        let peer = self.peers.entry(node).or_default();
        peer.alive = alive;
        if alive {
            peer.last_heard_ns = Some(now_ns);
        }
    }

    /// Takes one message that arrived on `key` at `now_ns`: decodes it with every check of
    /// the wire crate and dispatches it. A bad message is rejected whole, nothing else
    /// changes.
    pub fn on_message(&mut self, now_ns: u64, key: &str, bytes: &[u8]) -> Result<(), InputError> {
        self.counters.messages_in += 1;
        let result = self.dispatch(now_ns, key, bytes);
        if result.is_err() {
            self.counters.messages_rejected += 1;
        }
        result
    }

    fn dispatch(&mut self, now_ns: u64, key: &str, bytes: &[u8]) -> Result<(), InputError> {
        let wire = |source| InputError::Wire {
            key: key.to_owned(),
            source,
        };
        let parsed = keys::parse(key).map_err(wire)?;
        if parsed.mission() != &self.options.mission {
            return Err(InputError::OtherMission {
                key: key.to_owned(),
            });
        }
        let (header, message) = decode_any(bytes).map_err(wire)?;
        if parsed.kind() != Some(header.kind) {
            return Err(InputError::KindMismatch {
                key: key.to_owned(),
                got: header.kind,
                want: parsed.kind(),
            });
        }
        if header.sender == self.me {
            return Err(InputError::Own {
                key: key.to_owned(),
            });
        }
        let is_master = self.role() == RobotRole::Master;
        let peer = self.peers.entry(header.sender).or_default();
        peer.last_heard_ns = Some(now_ns);
        match (parsed, message) {
            (ParsedKey::Robot { robot, .. }, AnyMessage::Command(cmd))
                if robot == self.options.robot =>
            {
                self.apply_command(&cmd, header.stamp_ns, now_ns);
            }
            (_, AnyMessage::PoseEstimate(p)) => peer.last_pose = Some(p),
            (_, AnyMessage::Status(s)) => peer.last_status = Some(s),
            (ParsedKey::Submap { robot, seq, .. }, AnyMessage::SubmapChunk(c))
                if c.submap.robot == robot && c.submap.seq == seq =>
            {
                self.replication.on_chunk(now_ns, c);
            }
            (ParsedKey::SubmapIndex { robot, .. }, AnyMessage::SubmapIndex(i))
                if header.sender == NodeId::Robot(robot) =>
            {
                self.replication.on_index(now_ns, robot, i);
            }
            (ParsedKey::SubmapRequest { robot, .. }, AnyMessage::SubmapRequest(r))
                if robot == self.options.robot =>
            {
                self.replication.on_request(&r);
            }
            (_, AnyMessage::GlobalMapSummary(s)) if header.sender == NodeId::Robot(s.master) => {
                self.global.on_summary(now_ns, self.election.master(), s);
            }
            (_, AnyMessage::ConstraintDecision(d)) => self.global.on_decision(&d),
            (_, AnyMessage::FrontierAssignment(a)) if header.sender == NodeId::Robot(a.master) => {
                self.autonomy.set_master(self.election.master());
                self.autonomy.on_assignment(now_ns, self.options.robot, &a);
                if self.election.master() == Some(a.master) {
                    self.assigner.observe(&a);
                }
                self.take_assigned_goals(now_ns, &a);
            }
            (_, AnyMessage::ObjectOfInterest(o)) => self.objects.on_remote(now_ns, &o, is_master),
            (ParsedKey::Mark { id, .. }, AnyMessage::MapMark(mark)) => {
                let change = self.marks.on_mark(id, header.sender, mark).map_err(|why| {
                    InputError::Mark {
                        key: key.to_owned(),
                        why,
                    }
                })?;
                match change {
                    GoalChange::New => {
                        let global_from_local = self.global_from_local();
                        self.start_goal(now_ns, global_from_local);
                    }
                    GoalChange::Withdrawn { started: true } => self.goal_withdrawn(now_ns),
                    GoalChange::Withdrawn { started: false } | GoalChange::None => {}
                }
            }
            // Scans and odometry of others: the centralised mode's input (not yet used).
            _ => {}
        }
        Ok(())
    }

    fn apply_command(&mut self, cmd: &Command, stamp_ns: u64, now_ns: u64) {
        match self.commands.apply(cmd, stamp_ns, now_ns) {
            Ok(()) => {
                self.counters.commands_applied += 1;
                // The newest instruction wins over a goal mark.
                self.marks.on_operator_command();
                self.autonomy.on_command(cmd);
                tracing::debug!(command = ?cmd, "command applied");
            }
            Err(why) => {
                self.counters.commands_rejected += 1;
                // Expired teleop is normal with a stale console: not worth a WARN.
                if why != Rejected::Expired {
                    tracing::debug!(command = ?cmd, ?why, "command rejected");
                }
            }
        }
    }

    /// Starts the goal mark that is this robot's instruction, when it is not started yet
    /// and can be placed with `global_from_local` (node::marks): a go-to like the
    /// operator's, through the command state (refused while e-stopped, driven by hand, or
    /// not steerable).
    fn start_goal(&mut self, now_ns: u64, global_from_local: Option<Pose2>) {
        let Some(start) = self.marks.goal_to_start(global_from_local) else {
            return;
        };
        #[allow(clippy::cast_possible_truncation)]
        let goto = Command::Mission(MissionCommand::GoTo {
            x_m: start.local_m.0 as f32,
            y_m: start.local_m.1 as f32,
        });
        if self.commands.mode(now_ns) == Mode::Teleop {
            // Someone driving by hand right now outranks the mark (and a go-to would end
            // the teleop between two of its commands).
            self.marks.goal_refused();
            tracing::debug!(
                id = start.id,
                "goal mark refused: the robot is driven by hand"
            );
            return;
        }
        match self.commands.apply(&goto, now_ns, now_ns) {
            Ok(()) => {
                self.marks.goal_started(start.id);
                self.autonomy.go_to(start.local_m, start.global_m);
                tracing::debug!(
                    id = start.id,
                    x_m = start.local_m.0,
                    y_m = start.local_m.1,
                    "going to the goal mark"
                );
            }
            Err(why) => {
                self.marks.goal_refused();
                tracing::debug!(id = start.id, ?why, "goal mark refused");
            }
        }
    }

    /// The goal marks for any robot in an assignment of the current master: the one
    /// handed to this robot becomes its goal (as if the mark named it), one it had taken
    /// and the master handed to another robot is let go (node::marks).
    fn take_assigned_goals(&mut self, now_ns: u64, a: &FrontierAssignment) {
        if self.election.master() != Some(a.master) {
            return;
        }
        let me = self.options.robot;
        let mine = a
            .goal_of(me)
            .and_then(|g| g.mark.map(|id| (id, (f64::from(g.x_m), f64::from(g.y_m)))));
        let others: Vec<u32> = a
            .mark_takers()
            .filter(|&(_, robot)| robot != me)
            .map(|(mark, _)| mark)
            .collect();
        match self.marks.on_assigned_goals(mine, &others) {
            GoalChange::New => {
                let global_from_local = self.global_from_local();
                self.start_goal(now_ns, global_from_local);
            }
            GoalChange::Withdrawn { started: true } => self.goal_withdrawn(now_ns),
            GoalChange::Withdrawn { started: false } | GoalChange::None => {}
        }
    }

    /// The goal mark the robot was going to (or holding) was removed: back to exploring.
    fn goal_withdrawn(&mut self, now_ns: u64) {
        let explore = Command::Mission(MissionCommand::Explore);
        match self.commands.apply(&explore, now_ns, now_ns) {
            Ok(()) => {
                self.autonomy.on_command(&explore);
                tracing::debug!("goal mark removed: exploring again");
            }
            Err(why) => tracing::debug!(?why, "goal mark removed; cannot explore"),
        }
    }

    /// The mode reported in status at `now_ns`.
    pub fn mode(&self, now_ns: u64) -> Mode {
        self.commands.mode(now_ns)
    }

    /// The goal mark reported in status at `now_ns`: the one the robot is going to or
    /// holding while `GoingTo` (an operator's go-to point has none).
    pub fn goal_mark(&self, now_ns: u64) -> Option<u32> {
        (self.commands.mode(now_ns) == Mode::GoingTo)
            .then(|| self.marks.driving())
            .flatten()
    }

    /// This node's role (master election plugs in here).
    pub fn role(&self) -> RobotRole {
        self.election.role()
    }

    /// Where this robot's local frame sits in the global map frame, once a master has
    /// merged it (replication and the global map plug in here).
    pub fn global_from_local(&self) -> Option<Pose2> {
        self.global.global_from_local(self.options.robot)
    }

    /// The global map version this node holds, if any.
    pub fn map_version(&self) -> Option<MapVersion> {
        self.global.version()
    }

    /// Sub-map replication (held sub-maps, peers' indexes, counters).
    pub fn replication(&self) -> &Replication {
        &self.replication
    }

    /// The master election (who, and why).
    pub fn election(&self) -> &Election {
        &self.election
    }

    /// The global map this node holds or builds.
    pub fn global_map(&self) -> &GlobalMap {
        &self.global
    }

    /// Replaces the replication and merge pacing (defaults: [`ReplicationOptions`],
    /// [`MasterOptions`]). Call before the first input.
    pub fn set_global_options(&mut self, replication: ReplicationOptions, master: MasterOptions) {
        let archive = self.replication.archive();
        self.replication = Replication::new(self.options.robot, replication);
        if let Some((archive, cache_bytes)) = archive {
            self.replication.set_archive(archive, cache_bytes);
        }
        let execution = self.global.execution();
        self.global = GlobalMap::new(self.options.robot, master);
        self.global.set_execution(execution);
    }

    /// Where the master's merge updates run (default inline; the agent runs them on
    /// their own thread, see [`master::MergeExecution`]).
    pub fn set_merge_execution(&mut self, execution: master::MergeExecution) {
        self.global.set_execution(execution);
    }

    /// Waits up to `timeout` for a merge update still running on the merge thread (so
    /// the node can be inspected after a run).
    pub fn settle_merge(&mut self, timeout: std::time::Duration) {
        self.global.settle(timeout);
    }

    /// The node's durable sub-map store: held sub-maps it stores may leave memory, at
    /// most `cache_bytes` of their bodies kept (see [`replication`]). Without it every
    /// held sub-map stays in memory.
    pub fn set_submap_archive(
        &mut self,
        archive: std::sync::Arc<dyn replication::SubmapArchive>,
        cache_bytes: u64,
    ) {
        self.own_grids_archive = Some((std::sync::Arc::clone(&archive), cache_bytes));
        self.replication.set_archive(archive, cache_bytes);
        self.attach_own_grids();
    }

    /// Once the store and the own sub-maps' numbering are known: local SLAM's finished
    /// grids leave memory for the store too, within the same byte bound.
    fn attach_own_grids(&mut self) {
        let Some(base) = self.own_seq_base else {
            return;
        };
        if let Some((archive, cache_bytes)) = self.own_grids_archive.take() {
            let own = replication::OwnGrids::new(archive, self.options.robot, base);
            self.mapping
                .set_finished_archive(std::sync::Arc::new(own), cache_bytes);
        }
    }

    /// A sub-map read back from the store at start (own or received): held, not
    /// announced. Call before the first sensor input, so own new sub-maps are numbered
    /// after the restored ones.
    pub fn restore_submap(&mut self, submap: meshslam_wire::Submap) {
        self.replication.restore(submap);
    }

    /// A sub-map the store holds, restored at start by identity only (its body read back
    /// from the archive on demand: [`replication::Replication::restore_stored`]); needs
    /// [`Self::set_submap_archive`] first. Call before the first sensor input, like
    /// [`Self::restore_submap`]. Returns whether it is held.
    pub fn restore_stored_submap(&mut self, stored: &replication::StoredSubmap) -> bool {
        self.replication.restore_stored(stored)
    }

    /// A sub-map the store lost (corrupt entry): known to exist, fetched again from a
    /// peer, its id never reused. Call before the first sensor input, like
    /// [`Self::restore_submap`].
    pub fn expect_submap(&mut self, id: meshslam_wire::SubmapId) {
        self.replication.expect(id);
    }

    /// Sub-maps newly held (own and received) since the last call: what the runner
    /// persists.
    pub fn take_new_submaps(&mut self) -> Vec<std::sync::Arc<meshslam_wire::Submap>> {
        self.replication.take_fresh()
    }

    /// Hands local SLAM's newly finished sub-maps to replication, in index order.
    fn collect_own_submaps(&mut self) {
        let robot = self.options.robot;
        for (submap, local_from_submap) in self.mapping.finished_submaps_from(self.own_next_index) {
            self.own_next_index = submap.id.0 + 1;
            let base = match self.own_seq_base {
                Some(b) => b,
                None => {
                    let b = self.replication.next_own_seq();
                    self.own_seq_base = Some(b);
                    self.attach_own_grids();
                    b
                }
            };
            let seq = base.saturating_add(submap.id.0);
            match replication::to_wire(robot, seq, &submap, &local_from_submap) {
                Ok(w) => self.replication.add_own(w),
                Err(err) => tracing::warn!(%err, "a finished sub-map cannot be shared"),
            }
        }
    }

    /// Live robots (liveliness) and the eligible ones among them: their latest index says
    /// so. Eligibility is configuration, so an old index still tells it; liveliness alone
    /// is the failure detector. (Requiring a fresh index made a master that was busy
    /// merging for a few seconds lose its role to the next robot, and the two flap.)
    fn live_robots(&self) -> (BTreeSet<RobotId>, BTreeSet<RobotId>) {
        let mut alive = BTreeSet::new();
        let mut eligible = BTreeSet::new();
        for (node, info) in &self.peers {
            if let (NodeId::Robot(r), true) = (node, info.alive) {
                alive.insert(*r);
                if self
                    .replication
                    .peer_latest(*r)
                    .is_some_and(|i| i.may_be_master)
                {
                    eligible.insert(*r);
                }
            }
        }
        (alive, eligible)
    }

    /// Election, replication and the global map: what is due at `now_ns`.
    fn poll_global(&mut self, now_ns: u64, out: &mut Vec<Outbound>) {
        let m = self.options.mission.clone();
        let (alive, eligible) = self.live_robots();
        self.election.update(now_ns, &eligible);
        self.global
            .set_master(self.election.role() == RobotRole::Master);
        self.replication
            .poll(now_ns, &m, &alive, &mut self.outbox, out);
        if self.replication.index_due(now_ns) {
            let mut index = self.replication.index();
            let d = self.election.current();
            index.may_be_master = self.options.may_be_master;
            index.master = d.master;
            index.candidates = d.candidates.clone();
            self.outbox.push(
                out,
                keys::submap_index(&m, self.options.robot),
                now_ns,
                index,
                TrafficClass::Control,
            );
        }
        self.global
            .poll(now_ns, &m, self.replication.held(), &mut self.outbox, out);
        if let Some(a) = self.assignment_round(now_ns) {
            self.autonomy.set_master(self.election.master());
            self.autonomy.on_assignment(now_ns, self.options.robot, &a);
            self.take_assigned_goals(now_ns, &a);
            self.outbox.push(
                out,
                keys::frontier_assignment(&m),
                now_ns,
                a,
                TrafficClass::Control,
            );
        }
    }

    /// While master (and taking part): the frontier assignment round due at `now_ns`.
    fn assignment_round(&mut self, now_ns: u64) -> Option<FrontierAssignment> {
        if !self.global.is_master() {
            self.assigner.stop();
            return None;
        }
        // Out on the merge thread: this round waits for it.
        let merger = self.global.merger()?;
        let version = self.global.version()?;
        // Exploring robots, and robots going somewhere (the assigner keeps those that
        // go to a goal mark it handed them).
        let takes_part = |mode: Mode| matches!(mode, Mode::Exploring | Mode::GoingTo);
        let mut candidates = Vec::new();
        let own_mode = self.commands.mode(now_ns);
        if takes_part(own_mode) {
            candidates.push(Candidate {
                robot: self.options.robot,
                global_from_local: self.global.global_from_local(self.options.robot),
                local_from_robot: self.mapping.local_from_robot(),
                mode: own_mode,
                goal_mark: self.goal_mark(now_ns),
            });
        }
        for (node, peer) in &self.peers {
            let (NodeId::Robot(r), true, Some(p)) = (node, peer.alive, peer.last_pose) else {
                continue;
            };
            let (mode, goal_mark) = peer
                .last_status
                .as_ref()
                .map_or((Mode::Exploring, None), |s| (s.mode, s.goal_mark));
            if p.frame != Frame::Local || !takes_part(mode) {
                continue;
            }
            candidates.push(Candidate {
                robot: *r,
                global_from_local: self.global.global_from_local(*r),
                local_from_robot: Pose2::new(
                    f64::from(p.x_m),
                    f64::from(p.y_m),
                    f64::from(p.theta_rad),
                ),
                mode,
                goal_mark,
            });
        }
        let own_placement = self.global.global_from_local(self.options.robot);
        let keep_out = self.marks.keep_out_global(own_placement);
        let marks: Vec<AnyGoal> = self
            .marks
            .any_goals_global(own_placement)
            .into_iter()
            .map(|(id, global_m)| AnyGoal { id, global_m })
            .collect();
        self.assigner.poll(
            now_ns,
            self.options.robot,
            merger,
            version,
            &candidates,
            self.autonomy.options(),
            &keep_out,
            &marks,
        )
    }

    /// The master's frontier assignment rounds (while master).
    pub fn assigner(&self) -> &Assigner {
        &self.assigner
    }

    /// The robot's pose in its local map frame (local SLAM's estimate).
    pub fn local_from_robot(&self) -> Pose2 {
        self.mapping.local_from_robot()
    }

    /// The wheel command at `now_ns`: e-stop and deadman first, then teleop, then the
    /// autonomy's own plan when the mission mode lets it drive (avoiding the danger zones
    /// of the operator's marks that can be placed in the local frame).
    ///
    /// A goal mark waiting for `global_from_local` starts here once the robot has it, and
    /// returning home goes to the home or nearest dock mark (node::marks).
    pub fn motion(&mut self, now_ns: u64) -> Motion {
        let global_from_local = self.global_from_local();
        self.motion_placed(now_ns, global_from_local)
    }

    /// [`Self::motion`] with the robot's `global_from_local` given (tests place it).
    fn motion_placed(&mut self, now_ns: u64, global_from_local: Option<Pose2>) -> Motion {
        self.start_goal(now_ns, global_from_local);
        match self.commands.motion(now_ns) {
            Motion::Autonomous => {
                let keep_out = self.marks.keep_out_local(global_from_local);
                let home_m = if self.autonomy.mode() == RobotMode::ReturnHome {
                    let p = self.mapping.local_from_robot();
                    self.marks
                        .return_point_local((p.x_m, p.y_m), global_from_local)
                } else {
                    self.marks.end_return();
                    (0.0, 0.0)
                };
                self.autonomy.set_master(self.election.master());
                self.autonomy
                    .motion(now_ns, &self.mapping, global_from_local, &keep_out, home_m)
            }
            other => other,
        }
    }

    /// Everything due for the mesh at `now_ns`.
    pub fn poll(&mut self, now_ns: u64) -> Vec<Outbound> {
        let m = self.options.mission.clone();
        let robot = self.options.robot;
        let mut out = Vec::new();
        if let Some(sample) = self.latest_odometry
            && self.schedule.odom.due(now_ns)
        {
            let p = sample.odometry.odom_from_robot;
            #[allow(clippy::cast_possible_truncation)]
            let payload = Odometry {
                x_m: p.x_m as f32,
                y_m: p.y_m as f32,
                theta_rad: p.theta_rad as f32,
                v_mps: sample.v_mps as f32,
                omega_radps: sample.omega_radps as f32,
            };
            self.outbox.push(
                &mut out,
                keys::robot(&m, robot, Topic::Odom),
                sample.odometry.stamp_ns,
                payload,
                TrafficClass::Sensor,
            );
        }
        if let Some(g) = self.latest_gyro
            && self.schedule.gyro.due(now_ns)
        {
            #[allow(clippy::cast_possible_truncation)]
            let payload = Gyro {
                yaw_rate_radps: g.yaw_rate_radps as f32,
            };
            self.outbox.push(
                &mut out,
                keys::robot(&m, robot, Topic::Gyro),
                g.stamp_ns,
                payload,
                TrafficClass::Sensor,
            );
        }
        if self.schedule.scan.due(now_ns)
            && let Some(scan) = self.pending_scan.take()
        {
            match outbox::wire_scan(&scan) {
                Ok(payload) => self.outbox.push(
                    &mut out,
                    keys::robot(&m, robot, Topic::Scan),
                    scan.stamp_ns,
                    payload,
                    TrafficClass::Sensor,
                ),
                Err(err) => tracing::trace!(%err, "scan cannot be sent; dropped"),
            }
        }
        if self.schedule.pose.due(now_ns)
            && let Some(estimate) = self.mapping.pose_estimate(Frame::Local)
        {
            self.outbox.push(
                &mut out,
                keys::robot(&m, robot, Topic::Pose),
                now_ns,
                estimate,
                TrafficClass::Pose,
            );
        }
        if self.schedule.status.due(now_ns) {
            let payload = Status {
                battery_pct: self.battery_pct,
                mode: self.commands.mode(now_ns),
                goal_mark: self.goal_mark(now_ns),
                role: self.role(),
                carries_relay: self.options.carries_relay,
                map: self.map_version(),
                link_summary: self.radio_links.clone(),
            };
            self.outbox.push(
                &mut out,
                keys::robot(&m, robot, Topic::Status),
                now_ns,
                payload,
                TrafficClass::Control,
            );
        }
        self.poll_global(now_ns, &mut out);
        let is_master = self.role() == RobotRole::Master;
        let global_from_local = self.global_from_local();
        for o in self.objects.due(now_ns, is_master, global_from_local) {
            self.outbox.push(
                &mut out,
                keys::ooi(&m, robot, o.id),
                now_ns,
                o,
                TrafficClass::Control,
            );
        }
        for o in &out {
            self.counters.messages_out += 1;
            self.counters.bytes_out += o.bytes.len() as u64;
        }
        out
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod mesh_tests;
