//! The agent's main loop around the sans-IO [`RobotNode`]: open the session, declare the
//! liveliness token, subscribe to `node.subscriptions()` and to every liveliness token of
//! the mission, restore the sub-map store, then step the drive, feed the node and publish
//! what `poll()` returns until shutdown. Each outbound key gets one declared publisher
//! (cached) with the priority and `Drop` congestion of its traffic class; a token bucket
//! (the robot's bandwidth budget) drops classes from the bottom when the link is short.

use std::collections::HashMap;
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use meshslam_relay::error::RunError;
use meshslam_relay::mesh::{MeshMode, open_session};
use meshslam_wire::keys::{self, ParsedKey, Topic};
use meshslam_wire::{MissionId, NodeId, RobotId};
use tokio::sync::mpsc;
use tracing::{debug, error, info, warn};
use zenoh::Session;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};

use crate::clock::{Clock, SystemClock};
use crate::config::{AgentConfig, BudgetConfig, DriveKind};
use crate::drive::SensorDriver;
use crate::drive::bus::{BusDrive, BusParams};
use crate::drive::replay::ReplayDrive;
use crate::drive::synthetic::{SyntheticDrive, SyntheticParams};
use crate::error::AgentError;
use crate::ingest::{self, Inbound, IngestShared};
use crate::node::master::MergeExecution;
use crate::node::objects::CameraModel;
use crate::node::{InputError, NodeOptions, Outbound, RobotNode, SensorInput, TrafficClass};
use crate::ratelimit::RateLimiter;
use crate::stats::{AgentStats, StatsSnapshot};
use crate::store::service::{self, StoreWriter};

/// Where a caller that scores the run (the simulator's real-time mission) gets the
/// node back when the agent stops.
pub type NodeSlot = Arc<std::sync::Mutex<Option<RobotNode>>>;

/// What the caller injects: the clock, the counters it wants to watch, and (for the
/// simulator) the robot's camera model and a slot for the node at the end.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub clock: Arc<dyn Clock>,
    pub stats: Arc<AgentStats>,
    /// The camera as the simulator models it (blobs are ignored without one).
    pub camera: Option<CameraModel>,
    /// Receives the node when the agent stops.
    pub node_slot: Option<NodeSlot>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            clock: Arc::new(SystemClock),
            stats: Arc::new(AgentStats::default()),
            camera: None,
            node_slot: None,
        }
    }
}

/// Commands are few and precious: their own small queue, never shared with scan floods.
const COMMAND_QUEUE: usize = 16;
/// Liveliness changes are few; losing one would show a dead robot alive.
const LIVELINESS_QUEUE: usize = 256;
/// Most declared publishers kept; further keys (old sub-maps' chunk keys) are put
/// through the session with the same QoS.
const MAX_PUBLISHERS: usize = 512;
/// Local SLAM takes scans at this rate at most (the scan stream's rate is separate).
const SLAM_SCAN_HZ: f64 = 10.0;
/// One loop step (local SLAM on a scan; the merge runs on its own thread) longer than this delays
/// commands and mesh input: worth a warning.
const SLOW_STEP: Duration = Duration::from_millis(500);
/// How long a stopping agent waits for a merge update still running (node inspection).
const SETTLE_MERGE: Duration = Duration::from_secs(30);

async fn make_drive(
    config: &AgentConfig,
    clock: &Arc<dyn Clock>,
) -> Result<Box<dyn SensorDriver>, AgentError> {
    Ok(match config.drive.kind {
        DriveKind::Synthetic => Box::new(SyntheticDrive::new(&SyntheticParams {
            seed: config.drive.seed,
            robot_id: config.robot_id,
            room_width_m: config.drive.room_width_m,
            room_height_m: config.drive.room_height_m,
        })),
        DriveKind::Replay => {
            let Some(file) = &config.drive.file else {
                return Err(meshslam_relay::error::ConfigError::invalid(
                    "drive.file",
                    "drive.kind = \"replay\" needs a file",
                )
                .into());
            };
            Box::new(ReplayDrive::open(file, config.drive.replay_range_max_m)?)
        }
        DriveKind::Bus => {
            let [x, y, theta] = config.drive.bus_robot_from_laser;
            let params = BusParams {
                robot: RobotId(config.robot_id),
                mission: meshslam_relay::config::check_mission(&config.mission)?,
                connect: config.drive.bus_connect.clone(),
                stale_ns: config.drive.bus_stale_ms.saturating_mul(1_000_000),
                robot_from_laser: meshslam_slam::pose::Pose2::new(x, y, theta),
            };
            Box::new(BusDrive::open(params, clock.clone()).await?)
        }
    })
}

/// Priority of a traffic class: commands and alerts > poses > sub-maps > raw scans.
fn priority(class: TrafficClass) -> Priority {
    match class {
        TrafficClass::Control => Priority::DataHigh,
        TrafficClass::Pose => Priority::Data,
        TrafficClass::Submap => Priority::DataLow,
        TrafficClass::Sensor => Priority::Background,
    }
}

/// The bandwidth budget: a token bucket over encoded bytes (see [`BudgetConfig`]).
#[derive(Debug)]
pub(crate) struct Budget {
    rate_bytes_per_s: f64,
    burst_bytes: f64,
    tokens: f64,
    last_ns: Option<u64>,
    pub dropped: HashMap<TrafficClass, u64>,
}

impl Budget {
    pub(crate) fn new(config: BudgetConfig) -> Self {
        #[allow(clippy::cast_precision_loss)]
        let burst = config.burst_bytes as f64;
        #[allow(clippy::cast_precision_loss)]
        let rate = config.bytes_per_s as f64;
        Self {
            rate_bytes_per_s: rate,
            burst_bytes: burst,
            tokens: burst,
            last_ns: None,
            dropped: HashMap::new(),
        }
    }

    /// Whether a message of `len` bytes of `class` may go at `now_ns` (and pays for it).
    /// Control always goes (and may overdraw by one burst); poses need a non-negative
    /// bucket, sub-map traffic the whole message, raw sensor data the message plus a
    /// quarter of the bucket in reserve.
    pub(crate) fn admit(&mut self, now_ns: u64, class: TrafficClass, len: usize) -> bool {
        if let Some(last) = self.last_ns {
            #[allow(clippy::cast_precision_loss)]
            let dt_s = now_ns.saturating_sub(last) as f64 * 1e-9;
            self.tokens = (self.tokens + dt_s * self.rate_bytes_per_s).min(self.burst_bytes);
        }
        self.last_ns = Some(now_ns);
        #[allow(clippy::cast_precision_loss)]
        let len = len as f64;
        let ok = match class {
            TrafficClass::Control => self.tokens - len >= -self.burst_bytes,
            TrafficClass::Pose => self.tokens >= 0.0,
            TrafficClass::Submap => self.tokens >= len,
            TrafficClass::Sensor => self.tokens >= len + 0.25 * self.burst_bytes,
        };
        if ok {
            self.tokens -= len;
        } else {
            *self.dropped.entry(class).or_default() += 1;
        }
        ok
    }
}

/// One declared publisher per key, with its class's QoS.
struct Publishers<'s> {
    session: &'s Session,
    cache: HashMap<String, Publisher<'static>>,
    stats: Arc<AgentStats>,
    error_log: RateLimiter,
}

impl Publishers<'_> {
    async fn send(&mut self, o: Outbound, now_ns: u64) {
        let prio = priority(o.class);
        if !self.cache.contains_key(&o.key) && self.cache.len() < MAX_PUBLISHERS {
            match self
                .session
                .declare_publisher(o.key.clone())
                // Never `Block`: a blocked transport is closed after 5 s, and big payloads
                // (sub-map chunks) are fetched again when dropped.
                .congestion_control(CongestionControl::Drop)
                .priority(prio)
                .await
            {
                Ok(p) => {
                    self.cache.insert(o.key.clone(), p);
                }
                Err(e) => {
                    self.failed(&o.key, &e.to_string(), now_ns);
                    return;
                }
            }
        }
        let topic = match keys::parse(&o.key) {
            Ok(ParsedKey::Robot { topic, .. }) => Some(topic),
            _ => None,
        };
        let result = match self.cache.get(&o.key) {
            Some(p) => p.put(o.bytes).await,
            None => {
                self.session
                    .put(o.key.clone(), o.bytes)
                    .congestion_control(CongestionControl::Drop)
                    .priority(prio)
                    .await
            }
        };
        match result {
            Ok(()) => {
                let s = &self.stats;
                let counter = match topic {
                    Some(Topic::Scan) => Some(&s.published_scans),
                    Some(Topic::Odom) => Some(&s.published_odom),
                    Some(Topic::Gyro) => Some(&s.published_gyro),
                    Some(Topic::Pose) => Some(&s.published_poses),
                    Some(Topic::Status) => Some(&s.published_status),
                    _ => None,
                };
                if let Some(c) = counter {
                    AgentStats::bump(c);
                }
            }
            Err(e) => self.failed(&o.key, &e.to_string(), now_ns),
        }
    }

    fn failed(&self, key: &str, reason: &str, now_ns: u64) {
        let total = AgentStats::bump(&self.stats.publish_errors);
        if self.error_log.allow(now_ns) {
            // The message is lost (streams supersede it; sub-maps are fetched again).
            error!(key, reason, publish_errors = total, "publish failed");
        }
    }
}

/// Battery model (these drives have no battery sensor): 0.5 %/min standing, plus 2 % per
/// 100 m driven.
#[allow(clippy::cast_possible_truncation, clippy::cast_precision_loss)]
fn battery_pct(elapsed_ns: u64, path_m: f64) -> f32 {
    let minutes = elapsed_ns as f64 / 60e9;
    (100.0 - 0.5 * minutes - 0.02 * path_m).clamp(0.0, 100.0) as f32
}

/// Runs the agent until `shutdown` resolves; returns the final counters.
pub async fn run(
    config: AgentConfig,
    options: RunOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<StatsSnapshot, AgentError> {
    config.validate()?;
    let mission = meshslam_relay::config::check_mission(&config.mission)?;
    let robot = RobotId(config.robot_id);
    let RunOptions {
        clock,
        stats,
        camera,
        node_slot,
    } = options;
    let mut drive = make_drive(&config, &clock).await?;

    let mode = if config.carries_relay {
        MeshMode::Router
    } else {
        MeshMode::Peer
    };
    let session = open_session(&config.mesh, mode, &config.region_name()).await?;
    info!(
        robot = %robot, mission = %mission, zid = %session.zid(), ?mode,
        region = config.region_name(), drive = drive.name(), "agent joined the mesh"
    );
    let result = serve(
        &config,
        &mission,
        robot,
        drive.as_mut(),
        &session,
        clock,
        &stats,
        (camera, node_slot),
        shutdown,
    )
    .await;
    stats.ready.store(false, Ordering::Release);
    if let Err(err) = session.close().await {
        warn!(%err, "closing the Zenoh session failed");
    }
    info!(robot = %robot, "agent stopped");
    result.map(|()| stats.snapshot())
}

/// Opens the store (on a blocking thread), hands every stored sub-map to the node (by
/// identity: the bodies stay on disk until needed) and
/// tells it which ones a damaged entry lost (before any sensor input), then starts the
/// store's writer thread.
async fn restore(
    config: &AgentConfig,
    node: &mut RobotNode,
    stats: &AgentStats,
) -> Option<StoreWriter> {
    let dir = config.store_dir.clone()?;
    let opened = tokio::task::spawn_blocking({
        let dir = dir.clone();
        move || service::open_and_read(dir)
    })
    .await;
    let (store, restored) = match opened {
        Ok(Ok(s)) => s,
        Ok(Err(err)) => {
            error!(%err, dir = %dir.display(), "cannot open the sub-map store; sub-maps stay in memory only");
            return None;
        }
        Err(err) => {
            error!(%err, dir = %dir.display(), "opening the sub-map store failed; sub-maps stay in memory only");
            return None;
        }
    };
    // Each damaged entry was logged (WARN, file and reason) as it was quarantined.
    let quarantined = restored.report.quarantined.len();
    stats
        .store_quarantined
        .store(quarantined as u64, Ordering::Relaxed);
    stats
        .store_restored
        .store(restored.submaps.len() as u64, Ordering::Relaxed);
    let count = restored.submaps.len();
    // Held sub-maps' bodies may leave memory once stored: read back from here on demand.
    node.set_submap_archive(
        Arc::new(store.reader()),
        config.store_cache_kib.saturating_mul(1024),
    );
    // By identity only: bodies stay in the store until a peer or the merge needs them.
    for s in &restored.submaps {
        node.restore_stored_submap(s);
    }
    for &id in &restored.lost {
        node.expect_submap(id);
    }
    if quarantined > 0 {
        warn!(
            dir = %dir.display(), quarantined, lost = ?restored.lost, lost_unknown = restored.lost_unknown,
            "sub-map store had damaged entries: moved to quarantine/, fetching them again from peers"
        );
    }
    info!(dir = %dir.display(), restored = count, temp_files_removed = restored.report.temp_files_removed, "sub-map store opened");
    match StoreWriter::spawn(store, stats.store_written.clone()) {
        Ok(w) => Some(w),
        Err(err) => {
            error!(%err, "cannot start the store writer thread; sub-maps stay in memory only");
            None
        }
    }
}

/// Hands the sub-maps the node newly holds to the store's writer thread (never blocks).
fn persist(store: Option<&mut StoreWriter>, node: &mut RobotNode) {
    let fresh = node.take_new_submaps();
    if let Some(store) = store {
        store.submit(fresh);
    }
}

/// Takes one inbound message: the robot streams keep their sender check and per-peer
/// counters ([`ingest::handle_peer`]); everything then goes through the node.
fn take_inbound(shared: &IngestShared, node: &mut RobotNode, msg: &Inbound, now_ns: u64) {
    let robot_stream = matches!(
        keys::parse(&msg.key),
        Ok(ParsedKey::Robot { topic, .. }) if topic != Topic::Cmd
    );
    if robot_stream && !ingest::handle_peer(shared, msg) {
        return;
    }
    match node.on_message(now_ns, &msg.key, &msg.bytes) {
        Ok(()) => {
            if !robot_stream {
                AgentStats::bump(&shared.stats.received);
            }
        }
        // Our own publications come back through our subscriptions.
        Err(InputError::Own { .. }) => {}
        Err(err) => {
            if !robot_stream {
                shared.malformed(&msg.key, &err);
            } else {
                debug!(%err, "peer message not taken by the node");
            }
        }
    }
}

/// Local SLAM on the new input and what is due to publish. On a multi-thread runtime the
/// worker is handed over to tokio meanwhile (`block_in_place`), so tasks queued behind this
/// agent (its own subscriptions' queues, other agents of an in-process simulation) move to
/// another worker instead of waiting for the scan to be matched.
fn compute_step(node: &mut RobotNode, input: &SensorInput, now_ns: u64) -> Vec<Outbound> {
    let mut step = || {
        node.on_sensors(input);
        node.poll(now_ns)
    };
    match tokio::runtime::Handle::try_current().map(|h| h.runtime_flavor()) {
        Ok(tokio::runtime::RuntimeFlavor::MultiThread) => tokio::task::block_in_place(step),
        _ => step(),
    }
}

#[allow(clippy::too_many_arguments, clippy::too_many_lines)]
async fn serve(
    config: &AgentConfig,
    mission: &MissionId,
    robot: RobotId,
    drive: &mut dyn SensorDriver,
    session: &Session,
    clock: Arc<dyn Clock>,
    stats: &Arc<AgentStats>,
    (camera, node_slot): (Option<CameraModel>, Option<NodeSlot>),
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), AgentError> {
    let zerr = |context| move |e: zenoh::Error| AgentError::from(RunError::zenoh(context, e));
    let me = NodeId::Robot(robot);
    let mut node = RobotNode::new(NodeOptions::from_config(config, drive.steerable())?);
    // A merge update can take seconds: it must not hold up commands and local SLAM.
    node.set_merge_execution(MergeExecution::Background);
    if let Some(camera) = camera.or_else(|| config.camera.map(|c| c.model())) {
        node.set_camera(camera);
    }
    let mut store = restore(config, &mut node, stats).await;

    let token = session
        .liveliness()
        .declare_token(keys::alive(mission, me))
        .await
        .map_err(zerr("declare liveliness token"))?;

    let shared = Arc::new(IngestShared::new(stats.clone(), clock.clone(), robot));
    let (peer_tx, mut peer_rx) = mpsc::channel::<Inbound>(config.ingest_queue);
    let (cmd_tx, mut cmd_rx) = mpsc::channel::<Inbound>(COMMAND_QUEUE);
    let (alive_tx, mut alive_rx) = mpsc::channel::<(NodeId, bool)>(LIVELINESS_QUEUE);
    let own_cmd = keys::robot(mission, robot, Topic::Cmd);
    let mut subscribers = Vec::new();
    for key in node.subscriptions() {
        let tx = if key == own_cmd {
            cmd_tx.clone()
        } else {
            peer_tx.clone()
        };
        subscribers.push(
            session
                .declare_subscriber(key)
                .callback(ingest::callback(tx, shared.clone()))
                .await
                .map_err(zerr("declare subscriber"))?,
        );
    }
    drop(peer_tx);
    drop(cmd_tx);
    let alive_shared = shared.clone();
    let alive_sub = session
        .liveliness()
        .declare_subscriber(keys::alive_all(mission))
        .history(true)
        .callback(move |sample: Sample| {
            let Ok((_, node)) = keys::parse_alive(sample.key_expr().as_str()) else {
                return;
            };
            if alive_tx
                .try_send((node, sample.kind() == SampleKind::Put))
                .is_err()
            {
                AgentStats::bump(&alive_shared.stats.dropped);
                warn!(%node, "liveliness queue full: a presence change was dropped");
            }
        })
        .await
        .map_err(zerr("declare liveliness subscriber"))?;

    let mut publishers = Publishers {
        session,
        cache: HashMap::new(),
        stats: stats.clone(),
        error_log: RateLimiter::new(1_000_000_000),
    };
    let mut budget = Budget::new(config.budget);
    let started_ns = clock.now_ns();
    let drive_log = RateLimiter::new(5_000_000_000);
    let budget_log = RateLimiter::new(10_000_000_000);
    let slow_log = RateLimiter::new(10_000_000_000);
    let mut replay_end_logged = false;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let slam_period_ns = (1e9 / SLAM_SCAN_HZ) as u64;
    let mut next_scan_ns = 0u64;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let step = Duration::from_nanos((1e9 / config.drive.step_hz) as u64);
    let mut ticker = tokio::time::interval(step);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    stats.ready.store(true, Ordering::Release);
    tokio::pin!(shutdown);

    loop {
        tokio::select! {
            () = &mut shutdown => break,
            Some(msg) = cmd_rx.recv() => {
                let before = node.counters();
                take_inbound(&shared, &mut node, &msg, clock.now_ns());
                let after = node.counters();
                stats.commands_applied.fetch_add(after.commands_applied - before.commands_applied, Ordering::Relaxed);
                stats.commands_rejected.fetch_add(after.commands_rejected - before.commands_rejected, Ordering::Relaxed);
                continue;
            }
            Some(msg) = peer_rx.recv() => {
                take_inbound(&shared, &mut node, &msg, clock.now_ns());
                continue;
            }
            Some((peer, alive)) = alive_rx.recv() => {
                node.on_liveliness(clock.now_ns(), peer, alive);
                continue;
            }
            _ = ticker.tick() => {}
        }
        let now_ns = clock.now_ns();
        let motion = node.motion(now_ns);
        if let Err(err) = drive.step(now_ns, motion)
            && drive_log.allow(now_ns)
        {
            warn!(%err, "sensor drive reported an error; skipping the bad record");
        }
        if drive.finished() && !replay_end_logged {
            info!("replay reached the end of its log: sensor streams stop, status goes on");
            replay_end_logged = true;
        }
        let mut input = SensorInput {
            odometry: drive.odometry(),
            gyro: drive.gyro(),
            sonar: drive.take_sonar(),
            blobs: drive.take_blobs(),
            radio_links: drive.take_radio_links(),
            battery_pct: Some(drive.battery_pct().unwrap_or_else(|| {
                battery_pct(now_ns.saturating_sub(started_ns), node.mapping().path_m())
            })),
            ..SensorInput::default()
        };
        if now_ns >= next_scan_ns {
            next_scan_ns = now_ns + slam_period_ns;
            match drive.take_scan() {
                Ok(s) => input.scan = s,
                Err(err) => {
                    if drive_log.allow(now_ns) {
                        warn!(%err, "sensor drive failed to produce a scan");
                    }
                }
            }
        }
        let step_started = std::time::Instant::now();
        let polled = compute_step(&mut node, &input, now_ns);
        let step = step_started.elapsed();
        if step > SLOW_STEP && slow_log.allow(now_ns) {
            warn!(
                took_ms = step.as_millis(),
                "agent step (local SLAM) was slow: commands and mesh input waited meanwhile"
            );
        }
        for o in polled {
            if budget.admit(now_ns, o.class, o.bytes.len()) {
                publishers.send(o, now_ns).await;
            } else if budget_log.allow(now_ns) {
                debug!(class = ?o.class, dropped = ?budget.dropped, "bandwidth budget short: messages dropped");
            }
        }
        persist(store.as_mut(), &mut node);
    }

    debug!("agent shutting down: undeclaring");
    persist(store.as_mut(), &mut node);
    if let Some(store) = store {
        // What is queued still goes to disk (off the executor).
        if let Err(err) = tokio::task::spawn_blocking(move || store.close()).await {
            error!(%err, "the store writer did not finish; recent sub-maps may not be on disk");
        }
    }
    stats.ready.store(false, Ordering::Release);
    drop(subscribers);
    drop(alive_sub);
    if let Err(err) = token.undeclare().await {
        warn!(%err, "undeclaring the liveliness token failed");
    }
    if let Some(slot) = node_slot {
        // Whoever inspects the node wants its merge, not a job still on the merge thread.
        let settled = tokio::task::spawn_blocking(move || {
            node.settle_merge(SETTLE_MERGE);
            node
        })
        .await;
        match settled {
            Ok(node) => {
                *slot
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(node);
            }
            Err(err) => error!(%err, "settling the merge failed; the node is not handed back"),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_drops_sensor_first_and_never_control() {
        let mut b = Budget::new(BudgetConfig {
            bytes_per_s: 14_400,
            burst_bytes: 24 * 1024,
        });
        // Offer 10 s of everything at 50 Hz: 8 KiB chunks, 400 B scans, 60 B poses,
        // 100 B control.
        let (mut sent, mut offered) = (HashMap::new(), HashMap::new());
        for k in 0..500u64 {
            let now = k * 20_000_000;
            for (class, len) in [
                (TrafficClass::Control, 100),
                (TrafficClass::Pose, 60),
                (TrafficClass::Submap, 8 * 1024),
                (TrafficClass::Sensor, 400),
            ] {
                *offered.entry(class).or_insert(0u64) += len as u64;
                if b.admit(now, class, len) {
                    *sent.entry(class).or_insert(0u64) += len as u64;
                }
            }
        }
        let total: u64 = sent.values().sum();
        // 10 s at 14 400 B/s plus the initial bucket.
        assert!(total <= 14_400 * 10 + 24 * 1024 + 100, "{sent:?}");
        assert_eq!(
            sent[&TrafficClass::Control],
            offered[&TrafficClass::Control]
        );
        assert_eq!(sent[&TrafficClass::Pose], offered[&TrafficClass::Pose]);
        let share = |c| sent.get(&c).copied().unwrap_or(0) as f64 / offered[&c] as f64;
        assert!(
            share(TrafficClass::Sensor) < share(TrafficClass::Pose),
            "{sent:?}"
        );
        assert!(!b.dropped.contains_key(&TrafficClass::Control));
    }
}
