//! The console's side of the mesh: subscriptions that feed [`MissionState`], and the
//! command publisher.
//!
//! Zenoh callbacks only check the size and `try_send` the raw sample into a bounded queue
//! (a full queue drops and counts; Zenoh's receive threads never block). One task decodes
//! with the wire crate's strict decoder and applies the result to the state.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use meshslam_agent::clock::Clock;
use meshslam_relay::error::RunError;
use meshslam_wire::keys::{self, ParsedKey, Topic};
use meshslam_wire::{
    Command, ConstraintDecision, ConstraintList, Envelope, FrontierAssignment, GlobalMapSummary,
    GlobalMapTile, LaserScan, LinkQuality, MAX_MESSAGE_BYTES, MapMark, Message, MissionId, NodeId,
    ObjectOfInterest, PoseEstimate, RelayTelemetry, RobotId, Status, decode, encode,
};
use tokio::sync::mpsc;
use tracing::{trace, warn};
use zenoh::Session;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};

use crate::state::MissionState;

/// One raw inbound sample: a data sample's key and bytes, or a liveliness change.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Inbound {
    Data { key: String, bytes: Vec<u8> },
    Alive { key: String, alive: bool },
}

/// Counters of the ingest path.
#[derive(Debug, Default)]
pub struct IngestCounters {
    pub received: AtomicU64,
    /// Payload bytes of every sample received (Zenoh's framing not counted).
    pub received_bytes: AtomicU64,
    /// Of those, raw laser scans.
    pub scan_bytes: AtomicU64,
    pub dropped_queue_full: AtomicU64,
    pub malformed: AtomicU64,
}

/// Counts a sample that reached the console (what crossed the link).
pub(crate) fn count_sample(sample: &Sample, counters: &IngestCounters, scan: bool) {
    counters.received.fetch_add(1, Ordering::Relaxed);
    let len = sample.payload().len() as u64;
    counters.received_bytes.fetch_add(len, Ordering::Relaxed);
    if scan {
        counters.scan_bytes.fetch_add(len, Ordering::Relaxed);
    }
}

/// What every data subscription's callback does: count, check the size, `try_send` the
/// raw sample (a full queue drops and counts). `scan`: it came on the scan subscription.
pub(crate) fn forward_sample(
    sample: &Sample,
    tx: &mpsc::Sender<Inbound>,
    counters: &IngestCounters,
    scan: bool,
) {
    count_sample(sample, counters, scan);
    let len = sample.payload().len();
    let key = sample.key_expr().as_str();
    if len > MAX_MESSAGE_BYTES {
        counters.malformed.fetch_add(1, Ordering::Relaxed);
        return;
    }
    let inbound = Inbound::Data {
        key: key.to_owned(),
        bytes: sample.payload().to_bytes().into_owned(),
    };
    if tx.try_send(inbound).is_err() {
        counters.dropped_queue_full.fetch_add(1, Ordering::Relaxed);
    }
}

/// Declares every subscription of the console but the scans' and poses' (sampled, see
/// [`crate::sampling`]); the returned handles keep them alive.
pub(crate) async fn subscribe(
    session: &Session,
    mission: &MissionId,
    tx: &mpsc::Sender<Inbound>,
    counters: &Arc<IngestCounters>,
) -> Result<Subscriptions, RunError> {
    let mut exprs: Vec<String> = vec![keys::all_robots(mission, Topic::Status)];
    exprs.push(keys::all_links(mission));
    exprs.push(keys::all_relay_telemetry(mission));
    exprs.push(keys::all_ooi(mission));
    // The global map: its summary on map/global, its tiles on map/global/tile/<tx>/<ty>.
    exprs.push(keys::global_map_all(mission));
    exprs.push(keys::constraint_list(mission));
    exprs.push(keys::all_marks(mission));
    // The masters' task splits: who took each goal mark for any robot.
    exprs.push(keys::frontier_assignment(mission));
    let mut data = Vec::with_capacity(exprs.len());
    for expr in exprs {
        let tx = tx.clone();
        let counters = counters.clone();
        let sub = session
            .declare_subscriber(expr)
            .callback(move |sample: Sample| forward_sample(&sample, &tx, &counters, false))
            .await
            .map_err(|e| RunError::zenoh("declare subscriber", e))?;
        data.push(sub);
    }
    let alive_tx = tx.clone();
    let alive_counters = counters.clone();
    let alive = session
        .liveliness()
        .declare_subscriber(keys::alive_all(mission))
        .history(true)
        .callback(move |sample: Sample| {
            let inbound = Inbound::Alive {
                key: sample.key_expr().as_str().to_owned(),
                alive: sample.kind() == SampleKind::Put,
            };
            // Presence changes are few; losing one would show a dead robot as alive, so a
            // full queue is counted like any other drop and the silence timeout catches it.
            if alive_tx.try_send(inbound).is_err() {
                alive_counters
                    .dropped_queue_full
                    .fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .map_err(|e| RunError::zenoh("declare liveliness subscriber", e))?;
    Ok(Subscriptions {
        _data: data,
        _alive: alive,
    })
}

/// Keeps the console's subscriptions declared.
#[derive(Debug)]
pub(crate) struct Subscriptions {
    _data: Vec<zenoh::pubsub::Subscriber<()>>,
    _alive: zenoh::pubsub::Subscriber<()>,
}

fn robot_sender<P: Message>(env: &Envelope<P>, robot: RobotId) -> Result<(), String> {
    if env.sender == NodeId::Robot(robot) {
        Ok(())
    } else {
        Err(format!(
            "sender {} is not the key's robot {}",
            env.sender, robot.0
        ))
    }
}

/// A message only the master publishes (`what` names it in the error) must come from the
/// master robot it names.
fn master_sender<P: Message>(env: &Envelope<P>, master: RobotId, what: &str) -> Result<(), String> {
    if env.sender == NodeId::Robot(master) {
        Ok(())
    } else {
        Err(format!(
            "sender {} is not the {what}'s master robot {}",
            env.sender, master.0
        ))
    }
}

/// One inbound sample, decoded and checked (sender matches the key).
#[derive(Debug, Clone)]
pub(crate) enum Decoded {
    Alive {
        node: NodeId,
        alive: bool,
    },
    Status {
        robot: u16,
        status: Status,
    },
    Pose {
        robot: u16,
        stamp_ns: u64,
        pose: PoseEstimate,
    },
    Scan {
        robot: u16,
        stamp_ns: u64,
        scan: LaserScan,
    },
    Link(LinkQuality),
    Relay {
        relay: u16,
        telemetry: RelayTelemetry,
    },
    Ooi(ObjectOfInterest),
    MapSummary(GlobalMapSummary),
    /// The master's inter-robot constraints (merge review).
    Constraints(ConstraintList),
    /// A tile with its cells inflated and checked against its hash.
    MapTile {
        tile: GlobalMapTile,
        cells: Vec<u8>,
    },
    Mark {
        sender: NodeId,
        mark: MapMark,
    },
    /// A master's task split (who took which goal mark).
    Assignment(FrontierAssignment),
}

/// Decodes one sample with the wire crate's strict decoder. Errors are the reason it was
/// rejected.
pub(crate) fn decode_inbound(inbound: &Inbound) -> Result<Decoded, String> {
    match inbound {
        Inbound::Alive { key, alive } => {
            let (_, node) = keys::parse_alive(key).map_err(|e| e.to_string())?;
            Ok(Decoded::Alive {
                node,
                alive: *alive,
            })
        }
        Inbound::Data { key, bytes } => Ok(match keys::parse(key).map_err(|e| e.to_string())? {
            ParsedKey::Robot { robot, topic, .. } => match topic {
                Topic::Status => {
                    let env = decode::<Status>(bytes).map_err(|e| e.to_string())?;
                    robot_sender(&env, robot)?;
                    Decoded::Status {
                        robot: robot.0,
                        status: env.payload,
                    }
                }
                Topic::Pose => {
                    let env = decode::<PoseEstimate>(bytes).map_err(|e| e.to_string())?;
                    robot_sender(&env, robot)?;
                    Decoded::Pose {
                        robot: robot.0,
                        stamp_ns: env.stamp_ns,
                        pose: env.payload,
                    }
                }
                Topic::Scan => {
                    let env = decode::<LaserScan>(bytes).map_err(|e| e.to_string())?;
                    robot_sender(&env, robot)?;
                    Decoded::Scan {
                        robot: robot.0,
                        stamp_ns: env.stamp_ns,
                        scan: env.payload,
                    }
                }
                other => return Err(format!("topic {other} is not subscribed")),
            },
            ParsedKey::Link { .. } => {
                let env = decode::<LinkQuality>(bytes).map_err(|e| e.to_string())?;
                Decoded::Link(env.payload)
            }
            ParsedKey::RelayTelemetry { relay, .. } => {
                let env = decode::<RelayTelemetry>(bytes).map_err(|e| e.to_string())?;
                if env.sender != NodeId::Relay(relay) {
                    return Err(format!("sender {} is not relay {relay}", env.sender));
                }
                Decoded::Relay {
                    relay,
                    telemetry: env.payload,
                }
            }
            ParsedKey::Ooi { robot, .. } => {
                let env = decode::<ObjectOfInterest>(bytes).map_err(|e| e.to_string())?;
                if env.payload.robot != robot {
                    return Err("the object's robot is not the key's robot".to_owned());
                }
                Decoded::Ooi(env.payload)
            }
            ParsedKey::GlobalMap { .. } => {
                let env = decode::<GlobalMapSummary>(bytes).map_err(|e| e.to_string())?;
                master_sender(&env, env.payload.master, "summary")?;
                Decoded::MapSummary(env.payload)
            }
            ParsedKey::ConstraintList { .. } => {
                let env = decode::<ConstraintList>(bytes).map_err(|e| e.to_string())?;
                master_sender(&env, env.payload.master, "list")?;
                Decoded::Constraints(env.payload)
            }
            ParsedKey::GlobalMapTile { tx, ty, .. } => {
                let env = decode::<GlobalMapTile>(bytes).map_err(|e| e.to_string())?;
                if !matches!(env.sender, NodeId::Robot(_)) {
                    return Err(format!(
                        "sender {} of a map tile is not a robot",
                        env.sender
                    ));
                }
                if (env.payload.tx, env.payload.ty) != (tx, ty) {
                    return Err("the tile's place is not the key's".to_owned());
                }
                let cells = env.payload.decode_cells().map_err(|e| e.to_string())?;
                Decoded::MapTile {
                    tile: env.payload,
                    cells,
                }
            }
            ParsedKey::Mark { id, .. } => {
                let env = decode::<MapMark>(bytes).map_err(|e| e.to_string())?;
                if env.payload.id != id {
                    return Err("the mark's id is not the key's".to_owned());
                }
                if !matches!(env.sender, NodeId::Console(_)) {
                    return Err(format!("marks come from consoles, not {}", env.sender));
                }
                Decoded::Mark {
                    sender: env.sender,
                    mark: env.payload,
                }
            }
            ParsedKey::FrontierAssignment { .. } => {
                let env = decode::<FrontierAssignment>(bytes).map_err(|e| e.to_string())?;
                master_sender(&env, env.payload.master, "assignment")?;
                Decoded::Assignment(env.payload)
            }
            _ => return Err("not a key the console subscribes to".to_owned()),
        }),
    }
}

/// Applies one decoded sample to `state`.
pub(crate) fn apply_decoded(state: &mut MissionState, decoded: &Decoded, now_ns: u64) {
    match decoded {
        Decoded::Alive { node, alive } => state.on_alive(*node, *alive, now_ns),
        Decoded::Status { robot, status } => state.on_status(*robot, status, now_ns),
        Decoded::Pose { robot, pose, .. } => state.on_pose(*robot, pose, now_ns),
        Decoded::Scan { robot, scan, .. } => state.on_scan(*robot, scan, now_ns),
        Decoded::Link(link) => state.on_link(link, now_ns),
        Decoded::Relay { relay, telemetry } => state.on_relay(*relay, telemetry, now_ns),
        Decoded::Ooi(ooi) => state.on_ooi(ooi, now_ns),
        Decoded::MapSummary(summary) => state.on_map_summary(summary, now_ns),
        Decoded::Constraints(list) => state.on_constraints(list, now_ns),
        Decoded::MapTile { tile, cells } => state.on_map_tile(tile, cells.clone(), now_ns),
        Decoded::Mark { sender, mark } => state.on_mark(*sender, mark, now_ns),
        Decoded::Assignment(a) => state.on_assignment(a, now_ns),
    }
}

/// Where the ingest task sends what it receives besides the state.
#[derive(Debug, Default)]
pub(crate) struct IngestSinks {
    /// `--record`: every raw sample, before decoding (malformed ones too).
    pub recorder: Option<crate::record::Recorder>,
    /// The Foxglove WebSocket bridge: every sample that decoded.
    pub foxglove: Option<Arc<crate::foxglove_bridge::Bridge>>,
}

/// The ingest path after the queue: record, decode, apply, forward.
#[derive(Debug)]
pub(crate) struct Ingest {
    state: Arc<Mutex<MissionState>>,
    counters: Arc<IngestCounters>,
    sinks: IngestSinks,
    last_warn_ns: u64,
}

impl Ingest {
    pub(crate) fn new(
        state: Arc<Mutex<MissionState>>,
        counters: Arc<IngestCounters>,
        sinks: IngestSinks,
    ) -> Self {
        Self {
            state,
            counters,
            sinks,
            last_warn_ns: 0,
        }
    }

    /// Handles one sample received at `now_ns`; `false` when the state is gone (poisoned).
    pub(crate) fn handle(&mut self, inbound: &Inbound, now_ns: u64) -> bool {
        if let Some(recorder) = &mut self.sinks.recorder {
            recorder.record(inbound, now_ns);
        }
        let result = decode_inbound(inbound);
        match self.state.lock() {
            Ok(mut s) => match &result {
                Ok(decoded) => {
                    apply_decoded(&mut s, decoded, now_ns);
                    if let (Some(bridge), Decoded::MapSummary(_) | Decoded::MapTile { .. }) =
                        (&self.sinks.foxglove, decoded)
                    {
                        bridge.publish_map(s.global_map(), now_ns);
                    }
                }
                Err(_) => s.malformed += 1,
            },
            Err(_) => return false,
        }
        match result {
            Ok(decoded) => {
                if let Some(bridge) = &self.sinks.foxglove {
                    bridge.publish(&decoded, now_ns);
                }
                trace!("applied a mesh sample");
            }
            Err(reason) => {
                let total = self.counters.malformed.fetch_add(1, Ordering::Relaxed) + 1;
                if now_ns.saturating_sub(self.last_warn_ns) >= 1_000_000_000 {
                    self.last_warn_ns = now_ns;
                    let key = match inbound {
                        Inbound::Data { key, .. } | Inbound::Alive { key, .. } => key.as_str(),
                    };
                    warn!(key, %reason, malformed_total = total, "discarded a malformed message");
                }
            }
        }
        true
    }

    /// Finishes the recording, if any.
    pub(crate) async fn finish(mut self) -> Result<(), crate::error::ConsoleError> {
        match self.sinks.recorder.take() {
            Some(recorder) => recorder.finish().await,
            None => Ok(()),
        }
    }
}

/// Drains the inbound queue into the state until `stop` fires (then what is queued is
/// still applied) or the queue closes; then finishes the recording (if any).
pub(crate) async fn ingest_task(
    mut rx: mpsc::Receiver<Inbound>,
    state: Arc<Mutex<MissionState>>,
    clock: Arc<dyn Clock>,
    counters: Arc<IngestCounters>,
    sinks: IngestSinks,
    mut stop: tokio::sync::oneshot::Receiver<()>,
) -> Result<(), crate::error::ConsoleError> {
    let mut ingest = Ingest::new(state, counters, sinks);
    let mut stopping = false;
    loop {
        let inbound = if stopping {
            rx.recv().await
        } else {
            tokio::select! {
                biased;
                _ = &mut stop => {
                    stopping = true;
                    rx.close();
                    continue;
                }
                inbound = rx.recv() => inbound,
            }
        };
        let Some(inbound) = inbound else {
            break;
        };
        if !ingest.handle(&inbound, clock.now_ns()) {
            break;
        }
    }
    ingest.finish().await
}

/// Publishes commands to robots, as this console.
#[derive(Debug)]
pub struct CommandSender {
    /// `None` when replaying a recording: there is no mesh to command.
    session: Option<Session>,
    mission: MissionId,
    me: NodeId,
    seq: AtomicU64,
    clock: Arc<dyn Clock>,
}

impl CommandSender {
    pub(crate) fn new(
        session: Option<Session>,
        mission: MissionId,
        me: NodeId,
        clock: Arc<dyn Clock>,
    ) -> Self {
        Self {
            session,
            mission,
            me,
            seq: AtomicU64::new(0),
            clock,
        }
    }

    /// This console's node id.
    pub fn me(&self) -> NodeId {
        self.me
    }

    /// Publishes a map mark (reliably: robots must get it).
    pub async fn send_mark(&self, mark: &MapMark) -> Result<(), String> {
        let Some(session) = &self.session else {
            return Err(
                "this console is not on the mesh (it shows a recording or a simulation)".to_owned(),
            );
        };
        let envelope = Envelope::new(
            self.me,
            self.seq.fetch_add(1, Ordering::Relaxed),
            self.clock.now_ns(),
            mark.clone(),
        );
        let bytes = encode(&envelope).map_err(|e| e.to_string())?;
        session
            .put(keys::mark(&self.mission, mark.id), bytes)
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            .await
            .map_err(|e| format!("publishing the mark failed: {e}"))
    }

    /// Publishes the operator's reject (or restore) of an inter-robot constraint, reliably:
    /// every robot keeps the decisions (a new master applies them too).
    pub async fn send_decision(&self, decision: ConstraintDecision) -> Result<(), String> {
        let Some(session) = &self.session else {
            return Err(
                "this console is not on the mesh (it shows a recording or a simulation)".to_owned(),
            );
        };
        let envelope = Envelope::new(
            self.me,
            self.seq.fetch_add(1, Ordering::Relaxed),
            self.clock.now_ns(),
            decision,
        );
        let bytes = encode(&envelope).map_err(|e| e.to_string())?;
        session
            .put(keys::constraint_decision(&self.mission), bytes)
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            .await
            .map_err(|e| format!("publishing the decision failed: {e}"))
    }

    /// The console's clock (also used for teleop expiries).
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    /// Sends `command` to `robot`. E-stops go reliably at the highest priority (blocking
    /// briefly under congestion); teleop twists are dropped under congestion (a stale twist
    /// is worse than none: the deadman stops the robot).
    /// `stamp_ns` is the envelope's stamp: a teleop command's expiry is counted from it
    /// (`Command::ttl_ns`), so the caller that computed the expiry passes the same instant.
    pub async fn send(
        &self,
        robot: RobotId,
        command: Command,
        stamp_ns: u64,
    ) -> Result<(), String> {
        let envelope = Envelope::new(
            self.me,
            self.seq.fetch_add(1, Ordering::Relaxed),
            stamp_ns,
            command,
        );
        let bytes = encode(&envelope).map_err(|e| e.to_string())?;
        let (congestion, priority) = match command {
            Command::Teleop { .. } => (CongestionControl::Drop, Priority::InteractiveHigh),
            Command::Mission(meshslam_wire::MissionCommand::EStop) => {
                (CongestionControl::Block, Priority::RealTime)
            }
            Command::Mission(_) => (CongestionControl::Block, Priority::InteractiveHigh),
        };
        let Some(session) = &self.session else {
            return Err(
                "this console is not on the mesh (it shows a recording or a simulation)".to_owned(),
            );
        };
        session
            .put(keys::robot(&self.mission, robot, Topic::Cmd), bytes)
            .congestion_control(congestion)
            .priority(priority)
            .express(true)
            .await
            .map_err(|e| format!("publishing the command failed: {e}"))
    }
}
