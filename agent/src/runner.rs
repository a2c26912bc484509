//! The agent's main loop: open the session, declare liveliness, publishers and
//! subscribers, then step the drive and publish each stream at its rate until shutdown.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use meshslam_relay::error::RunError;
use meshslam_relay::mesh::{MeshMode, open_session};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    Command, Envelope, Frame, Gyro, LaserScan, Message, MissionId, NodeId, Odometry, PoseEstimate,
    RobotId, RobotRole, Status, encode,
};
use tokio::sync::mpsc;
use tracing::{debug, error, info, warn};
use zenoh::Session;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

use crate::clock::{Clock, SystemClock};
use crate::command::{CommandState, TeleopLimits};
use crate::config::{AgentConfig, DriveKind};
use crate::drive::replay::ReplayDrive;
use crate::drive::synthetic::{SyntheticDrive, SyntheticParams};
use crate::drive::{Motion, SensorDriver};
use crate::error::AgentError;
use crate::ingest::{self, Inbound, IngestShared};
use crate::ratelimit::RateLimiter;
use crate::stats::{AgentStats, StatsSnapshot};

/// What the caller injects: the clock and the counters it wants to watch.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub clock: Arc<dyn Clock>,
    pub stats: Arc<AgentStats>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            clock: Arc::new(SystemClock),
            stats: Arc::new(AgentStats::default()),
        }
    }
}

/// Commands are few and precious: their own small queue, never shared with scan floods.
const COMMAND_QUEUE: usize = 16;

fn make_drive(config: &AgentConfig) -> Result<Box<dyn SensorDriver>, AgentError> {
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
    })
}

/// A stream published at a fixed rate, with its own sequence numbers.
#[derive(Debug)]
struct Stream {
    publisher: Publisher<'static>,
    period_ns: Option<u64>,
    next_due_ns: u64,
    seq: u64,
}

impl Stream {
    async fn declare(
        session: &Session,
        mission: &MissionId,
        robot: RobotId,
        topic: Topic,
        hz: f64,
        priority: Priority,
    ) -> Result<Self, RunError> {
        let publisher = session
            .declare_publisher(keys::robot(mission, robot, topic))
            // Sensor streams are superseded by the next sample: never block on them.
            .congestion_control(CongestionControl::Drop)
            .priority(priority)
            .await
            .map_err(|e| RunError::zenoh("declare publisher", e))?;
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let period_ns = (hz > 0.0).then(|| (1e9 / hz) as u64);
        Ok(Self {
            publisher,
            period_ns,
            next_due_ns: 0,
            seq: 0,
        })
    }

    /// Whether a sample is due at `now_ns`; schedules the next one.
    fn due(&mut self, now_ns: u64) -> bool {
        let Some(period) = self.period_ns else {
            return false;
        };
        if now_ns < self.next_due_ns {
            return false;
        }
        // Keep the cadence; after a stall, restart it instead of bursting.
        self.next_due_ns = if self.next_due_ns == 0 || now_ns - self.next_due_ns > period {
            now_ns + period
        } else {
            self.next_due_ns + period
        };
        true
    }
}

/// Everything the publishing side needs.
#[derive(Debug)]
struct Outbox {
    me: NodeId,
    stats: Arc<AgentStats>,
    error_log: RateLimiter,
}

impl Outbox {
    async fn publish<P: Message>(
        &self,
        stream: &mut Stream,
        stamp_ns: u64,
        payload: P,
        counter: &std::sync::atomic::AtomicU64,
        now_ns: u64,
    ) {
        let env = Envelope::new(self.me, stream.seq, stamp_ns, payload);
        stream.seq += 1;
        let result = match encode(&env) {
            Ok(bytes) => stream.publisher.put(bytes).await.map_err(|e| e.to_string()),
            Err(e) => Err(e.to_string()),
        };
        match result {
            Ok(()) => {
                AgentStats::bump(counter);
            }
            Err(reason) => {
                let total = AgentStats::bump(&self.stats.publish_errors);
                if self.error_log.allow(now_ns) {
                    // The sample is lost (the next one supersedes it).
                    error!(key = %stream.publisher.key_expr(), %reason, publish_errors = total, "publish failed");
                }
            }
        }
    }
}

/// Odometry-only pose estimate (local SLAM replaces it): the odometry pose with a
/// covariance that grows with the distance driven.
#[derive(Debug, Default)]
struct DeadReckoning {
    path_m: f64,
    turned_rad: f64,
    last: Option<meshslam_slam::Pose2>,
}

impl DeadReckoning {
    fn update(&mut self, pose: meshslam_slam::Pose2) {
        if let Some(last) = self.last {
            let d = last.between(&pose);
            self.path_m += d.translation_norm_m();
            self.turned_rad += d.theta_rad.abs();
        }
        self.last = Some(pose);
    }

    #[allow(clippy::cast_possible_truncation)]
    fn estimate(&self) -> Option<PoseEstimate> {
        let pose = self.last?;
        // 2 % of distance (1 sigma) in position, 1 % of distance + 2 % of rotation in heading.
        let var_xy = (0.02 * self.path_m).powi(2) as f32 + 1e-6;
        let var_t = (0.01 * self.path_m + 0.02 * self.turned_rad).powi(2) as f32 + 1e-6;
        Some(PoseEstimate {
            x_m: pose.x_m as f32,
            y_m: pose.y_m as f32,
            theta_rad: pose.theta_rad as f32,
            covariance: [var_xy, 0.0, 0.0, var_xy, 0.0, var_t],
            frame: Frame::Local,
        })
    }

    /// Battery model (these drives have no battery sensor): 0.5 %/min standing, plus
    /// 2 % per 100 m driven.
    #[allow(clippy::cast_possible_truncation, clippy::cast_precision_loss)]
    fn battery_pct(&self, elapsed_ns: u64) -> f32 {
        let minutes = elapsed_ns as f64 / 60e9;
        (100.0 - 0.5 * minutes - 0.02 * self.path_m).clamp(0.0, 100.0) as f32
    }
}

#[allow(clippy::cast_possible_truncation)]
fn wire_scan(scan: &meshslam_slam::LaserScanInput) -> Result<LaserScan, meshslam_wire::WireError> {
    LaserScan::from_ranges_m(
        scan.angle_min_rad as f32,
        scan.angle_increment_rad as f32,
        scan.range_max_m as f32,
        &scan.ranges_m,
    )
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
    let me = NodeId::Robot(robot);
    let mut drive = make_drive(&config)?;
    let RunOptions { clock, stats } = options;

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
        me,
        drive.as_mut(),
        &session,
        clock,
        &stats,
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

#[allow(clippy::too_many_arguments, clippy::too_many_lines)]
async fn serve(
    config: &AgentConfig,
    mission: &MissionId,
    robot: RobotId,
    me: NodeId,
    drive: &mut dyn SensorDriver,
    session: &Session,
    clock: Arc<dyn Clock>,
    stats: &Arc<AgentStats>,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), AgentError> {
    let zerr = |context| move |e: zenoh::Error| AgentError::from(RunError::zenoh(context, e));
    let token = session
        .liveliness()
        .declare_token(keys::alive(mission, me))
        .await
        .map_err(zerr("declare liveliness token"))?;

    let rates = config.rates;
    let mut scan = Stream::declare(
        session,
        mission,
        robot,
        Topic::Scan,
        rates.scan_hz,
        Priority::DataLow,
    )
    .await?;
    let mut odom = Stream::declare(
        session,
        mission,
        robot,
        Topic::Odom,
        rates.odom_hz,
        Priority::Data,
    )
    .await?;
    let mut gyro = Stream::declare(
        session,
        mission,
        robot,
        Topic::Gyro,
        rates.gyro_hz,
        Priority::Data,
    )
    .await?;
    let mut pose = Stream::declare(
        session,
        mission,
        robot,
        Topic::Pose,
        rates.pose_hz,
        Priority::Data,
    )
    .await?;
    let mut status = Stream::declare(
        session,
        mission,
        robot,
        Topic::Status,
        rates.status_hz,
        Priority::DataHigh,
    )
    .await?;

    let shared = Arc::new(IngestShared::new(stats.clone(), clock.clone(), robot));
    let (peer_tx, mut peer_rx) = mpsc::channel::<Inbound>(config.ingest_queue);
    let (cmd_tx, mut cmd_rx) = mpsc::channel::<Inbound>(COMMAND_QUEUE);
    let mut topics = vec![Topic::Pose, Topic::Status];
    if config.may_be_master {
        topics.extend([Topic::Scan, Topic::Odom]);
    }
    let mut subscribers = Vec::new();
    for topic in topics {
        subscribers.push(
            session
                .declare_subscriber(keys::all_robots(mission, topic))
                .callback(ingest::callback(peer_tx.clone(), shared.clone()))
                .await
                .map_err(zerr("declare subscriber"))?,
        );
    }
    drop(peer_tx);
    let cmd_sub = session
        .declare_subscriber(keys::robot(mission, robot, Topic::Cmd))
        .callback(ingest::callback(cmd_tx, shared.clone()))
        .await
        .map_err(zerr("declare command subscriber"))?;

    let ingest_shared = shared.clone();
    let ingest_task = tokio::spawn(async move {
        while let Some(msg) = peer_rx.recv().await {
            ingest::handle_peer(&ingest_shared, &msg);
        }
    });

    let outbox = Outbox {
        me,
        stats: stats.clone(),
        error_log: RateLimiter::new(1_000_000_000),
    };
    let limits = TeleopLimits {
        max_speed_mps: config.teleop.max_speed_mps,
        max_turn_radps: config.teleop.max_turn_radps,
        max_horizon_ns: config.teleop.max_horizon_ms * 1_000_000,
    };
    let mut commands = CommandState::new(limits, drive.steerable(), config.explore_at_start);
    let mut reckoning = DeadReckoning::default();
    let started_ns = clock.now_ns();
    let drive_log = RateLimiter::new(5_000_000_000);
    let mut replay_end_logged = false;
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
                if let Some(env) = ingest::decode_command(&shared, &msg) {
                    apply_command(&mut commands, &env, clock.now_ns(), stats);
                }
                continue;
            }
            _ = ticker.tick() => {}
        }
        let now_ns = clock.now_ns();
        let motion = commands.motion(now_ns);
        if let Err(err) = drive.step(now_ns, motion)
            && drive_log.allow(now_ns)
        {
            warn!(%err, "sensor drive reported an error; skipping the bad record");
        }
        if drive.finished() && !replay_end_logged {
            info!("replay reached the end of its log: sensor streams stop, status goes on");
            replay_end_logged = true;
        }
        if let Some(sample) = drive.odometry() {
            reckoning.update(sample.odometry.odom_from_robot);
            if odom.due(now_ns) {
                let p = sample.odometry.odom_from_robot;
                #[allow(clippy::cast_possible_truncation)]
                let payload = Odometry {
                    x_m: p.x_m as f32,
                    y_m: p.y_m as f32,
                    theta_rad: p.theta_rad as f32,
                    v_mps: sample.v_mps as f32,
                    omega_radps: sample.omega_radps as f32,
                };
                outbox
                    .publish(
                        &mut odom,
                        sample.odometry.stamp_ns,
                        payload,
                        &stats.published_odom,
                        now_ns,
                    )
                    .await;
            }
        }
        if let Some(g) = drive.gyro()
            && gyro.due(now_ns)
        {
            #[allow(clippy::cast_possible_truncation)]
            let payload = Gyro {
                yaw_rate_radps: g.yaw_rate_radps as f32,
            };
            outbox
                .publish(
                    &mut gyro,
                    g.stamp_ns,
                    payload,
                    &stats.published_gyro,
                    now_ns,
                )
                .await;
        }
        if scan.due(now_ns) {
            match drive.take_scan() {
                Ok(Some(s)) => match wire_scan(&s) {
                    Ok(payload) => {
                        outbox
                            .publish(
                                &mut scan,
                                s.stamp_ns,
                                payload,
                                &stats.published_scans,
                                now_ns,
                            )
                            .await;
                    }
                    Err(err) => {
                        if drive_log.allow(now_ns) {
                            warn!(%err, "scan cannot be sent; dropped");
                        }
                    }
                },
                Ok(None) => {}
                Err(err) => {
                    if drive_log.allow(now_ns) {
                        warn!(%err, "sensor drive failed to produce a scan");
                    }
                }
            }
        }
        if pose.due(now_ns)
            && let Some(estimate) = reckoning.estimate()
        {
            outbox
                .publish(&mut pose, now_ns, estimate, &stats.published_poses, now_ns)
                .await;
        }
        if status.due(now_ns) {
            let payload = Status {
                battery_pct: reckoning.battery_pct(now_ns.saturating_sub(started_ns)),
                mode: commands.mode(now_ns),
                // Master election comes with the global-map issue.
                role: RobotRole::Follower,
                carries_relay: config.carries_relay,
                map: None,
                // Filled from the radio model once the simulator provides link quality.
                link_summary: Vec::new(),
            };
            outbox
                .publish(
                    &mut status,
                    now_ns,
                    payload,
                    &stats.published_status,
                    now_ns,
                )
                .await;
        }
    }

    debug!("agent shutting down: undeclaring");
    stats.ready.store(false, Ordering::Release);
    drop(subscribers);
    drop(cmd_sub);
    if let Err(err) = token.undeclare().await {
        warn!(%err, "undeclaring the liveliness token failed");
    }
    ingest_task.abort();
    Ok(())
}

fn apply_command(
    commands: &mut CommandState,
    env: &Envelope<Command>,
    now_ns: u64,
    stats: &AgentStats,
) {
    match commands.apply(&env.payload, env.stamp_ns, now_ns) {
        Ok(()) => {
            AgentStats::bump(&stats.commands_applied);
            debug!(sender = %env.sender, command = ?env.payload, "command applied");
        }
        Err(why) => {
            AgentStats::bump(&stats.commands_rejected);
            // Expired teleop is normal with a stale console: not worth a WARN each time.
            debug!(sender = %env.sender, command = ?env.payload, ?why, "command rejected");
        }
    }
    if commands.motion(now_ns) == Motion::Stop {
        debug!(mode = ?commands.mode(now_ns), "robot stopped");
    }
}
