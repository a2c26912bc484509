//! The simulator's sensor bus as a drive: the agent opens a second Zenoh session (a peer
//! dialling `drive.bus_connect`, multicast and gossip off) that link impairment never
//! touches, takes [`SensorFrame`]s from `bus/robot/<id>/sensors` and answers every step
//! with a [`MotionRequest`] on `bus/robot/<id>/motion`.
//!
//! - Frames go from Zenoh's callback through a bounded queue ([`FRAME_QUEUE`]); a full
//!   queue drops the frame (counted). A frame that does not decode strictly, or that a
//!   node other than the simulator sent, is counted as malformed and logged (rate
//!   limited); it never stops the drive.
//! - Stamps: frames stamped within [`SAME_CLOCK_NS`] of the agent's clock are taken as
//!   they are (the simulator shares the agent's clock); otherwise every stamp is moved
//!   onto the agent's clock by the first frame's offset.
//! - Stale bus: no frame for `drive.bus_stale_ms` and the robot is told to stop (zero
//!   twist), warned once per outage; the odometry and gyro stop too.
//! - Motion requests go to a publishing task through a bounded queue ([`MOTION_QUEUE`]);
//!   when it is full the request is dropped (the next step sends a fresh one).

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use meshslam_relay::error::RunError;
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use meshslam_slam::pose::Pose2;
use meshslam_slam::sensor::{GyroInput, LaserScanInput, OdometryInput, SonarInput};
use meshslam_wire::keys;
use meshslam_wire::{
    CameraBlob, Envelope, LinkSummary, MissionId, MotionRequest, NodeId, RobotId, SensorFrame,
    decode, encode,
};
use tokio::sync::mpsc;
use tracing::{debug, info, warn};
use zenoh::Session;
use zenoh::pubsub::Subscriber;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;

use super::{DriveError, Motion, OdometrySample, SensorDriver};
use crate::clock::Clock;
use crate::ratelimit::RateLimiter;

/// Frames queued between Zenoh's callback and the drive (the drive drains it every step).
pub const FRAME_QUEUE: usize = 16;
/// Motion requests queued for the publishing task.
pub const MOTION_QUEUE: usize = 8;
/// Frames stamped this close to the agent's clock keep their stamps.
pub const SAME_CLOCK_NS: i128 = 1_000_000_000;

/// What the bus drive needs.
#[derive(Debug, Clone)]
pub struct BusParams {
    pub robot: RobotId,
    pub mission: MissionId,
    /// The simulator's bus endpoints.
    pub connect: Vec<String>,
    /// No frame for this long: the robot stops.
    pub stale_ns: u64,
    pub robot_from_laser: Pose2,
}

/// Counters of the bus drive (shared with Zenoh's callback).
#[derive(Debug, Default)]
pub struct BusCounters {
    /// Frames taken into the queue.
    pub frames: AtomicU64,
    /// Frames that did not decode, or not from the simulator.
    pub malformed: AtomicU64,
    /// Frames dropped on a full queue.
    pub dropped: AtomicU64,
    /// Motion requests handed to the publisher.
    pub motion_sent: AtomicU64,
    /// Motion requests dropped (full queue, encode or publish failure).
    pub motion_dropped: AtomicU64,
    /// Times the bus went stale.
    pub stale_outages: AtomicU64,
}

/// A plain copy of [`BusCounters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    pub frames: u64,
    pub malformed: u64,
    pub dropped: u64,
    pub motion_sent: u64,
    pub motion_dropped: u64,
    pub stale_outages: u64,
}

impl BusCounters {
    pub fn snapshot(&self) -> BusStats {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        BusStats {
            frames: g(&self.frames),
            malformed: g(&self.malformed),
            dropped: g(&self.dropped),
            motion_sent: g(&self.motion_sent),
            motion_dropped: g(&self.motion_dropped),
            stale_outages: g(&self.stale_outages),
        }
    }
}

fn bump(c: &AtomicU64) -> u64 {
    c.fetch_add(1, Ordering::Relaxed) + 1
}

/// See the module docs.
#[derive(Debug)]
pub struct BusDrive {
    params: BusParams,
    session: Session,
    _subscriber: Subscriber<()>,
    frames_rx: mpsc::Receiver<Envelope<SensorFrame>>,
    motion_tx: mpsc::Sender<Vec<u8>>,
    counters: Arc<BusCounters>,
    /// Agent-clock time of the newest frame taken.
    last_frame_ns: Option<u64>,
    /// Tick of the newest frame (the motion request answers it).
    last_tick: u64,
    /// Agent clock minus frame stamps.
    offset_ns: Option<i128>,
    stale: bool,
    seq: u64,
    odometry: Option<OdometrySample>,
    gyro: Option<GyroInput>,
    scan: Option<LaserScanInput>,
    sonar: Option<SonarInput>,
    blobs: Vec<CameraBlob>,
    battery_pct: Option<f32>,
    /// The newest radio link report not yet taken.
    radio_links: Option<Vec<LinkSummary>>,
    convert_log: RateLimiter,
}

impl BusDrive {
    /// Opens the bus session, subscribes to this robot's frames and starts the motion
    /// publisher. The session dials in the background: the simulator may come up later.
    pub async fn open(params: BusParams, clock: Arc<dyn Clock>) -> Result<Self, RunError> {
        let mesh = MeshConfig {
            listen: Vec::new(),
            connect: params.connect.clone(),
            connect_timeout_ms: 0,
            multicast_scouting: false,
            gossip_scouting: false,
            region_name: Some(format!("bus-robot-{}", params.robot.0)),
            ..MeshConfig::default()
        };
        let session = open_session(&mesh, MeshMode::Peer, "bus").await?;
        let counters = Arc::new(BusCounters::default());
        let (frames_tx, frames_rx) = mpsc::channel(FRAME_QUEUE);
        let cb_counters = counters.clone();
        let bad_log = RateLimiter::new(5_000_000_000);
        let full_log = RateLimiter::new(5_000_000_000);
        let sensors_key = keys::bus_sensors(&params.mission, params.robot);
        let subscriber = session
            .declare_subscriber(sensors_key.clone())
            .callback(move |sample: Sample| {
                let bytes = sample.payload().to_bytes();
                let frame = match decode::<SensorFrame>(&bytes) {
                    Ok(f) if f.sender == NodeId::Simulator => f,
                    Ok(f) => {
                        let total = bump(&cb_counters.malformed);
                        if bad_log.allow(clock.now_ns()) {
                            warn!(sender = %f.sender, malformed_total = total, "sensor frame not from the simulator: ignored");
                        }
                        return;
                    }
                    Err(err) => {
                        let total = bump(&cb_counters.malformed);
                        if bad_log.allow(clock.now_ns()) {
                            warn!(%err, malformed_total = total, "malformed sensor frame: ignored");
                        }
                        return;
                    }
                };
                if frames_tx.try_send(frame).is_ok() {
                    bump(&cb_counters.frames);
                } else {
                    let total = bump(&cb_counters.dropped);
                    if full_log.allow(clock.now_ns()) {
                        warn!(dropped_total = total, "sensor frame queue full: frame dropped");
                    }
                }
            })
            .await
            .map_err(|e| RunError::zenoh("declare bus subscriber", e))?;
        let publisher = session
            .declare_publisher(keys::bus_motion(&params.mission, params.robot))
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::DataHigh)
            .await
            .map_err(|e| RunError::zenoh("declare bus publisher", e))?;
        let (motion_tx, mut motion_rx) = mpsc::channel::<Vec<u8>>(MOTION_QUEUE);
        let pub_counters = counters.clone();
        tokio::spawn(async move {
            while let Some(bytes) = motion_rx.recv().await {
                if let Err(err) = publisher.put(bytes).await {
                    let total = bump(&pub_counters.motion_dropped);
                    debug!(%err, motion_dropped_total = total, "motion request not published");
                }
            }
        });
        info!(robot = %params.robot, key = sensors_key, connect = ?params.connect, "sensor bus drive open");
        Ok(Self {
            params,
            session,
            _subscriber: subscriber,
            frames_rx,
            motion_tx,
            counters,
            last_frame_ns: None,
            last_tick: 0,
            offset_ns: None,
            stale: true,
            seq: 0,
            odometry: None,
            gyro: None,
            scan: None,
            sonar: None,
            blobs: Vec::new(),
            battery_pct: None,
            radio_links: None,
            convert_log: RateLimiter::new(5_000_000_000),
        })
    }

    /// The drive's counters (live).
    pub fn counters(&self) -> Arc<BusCounters> {
        self.counters.clone()
    }

    /// The bus session (its id, for logs and tests).
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Whether the robot is stopped for want of frames.
    pub fn is_stale(&self) -> bool {
        self.stale
    }

    fn stamp(&mut self, frame_ns: u64, now_ns: u64) -> u64 {
        let offset = *self.offset_ns.get_or_insert_with(|| {
            let d = i128::from(now_ns) - i128::from(frame_ns);
            if d.abs() < SAME_CLOCK_NS { 0 } else { d }
        });
        u64::try_from((i128::from(frame_ns) + offset).max(0)).unwrap_or(u64::MAX)
    }

    fn take_frame(&mut self, env: Envelope<SensorFrame>, now_ns: u64) {
        let stamp_ns = self.stamp(env.stamp_ns, now_ns);
        let f = env.payload;
        self.last_frame_ns = Some(now_ns);
        self.last_tick = f.tick;
        if let Some(o) = f.odometry {
            self.odometry = Some(OdometrySample {
                odometry: OdometryInput {
                    stamp_ns,
                    odom_from_robot: Pose2::new(
                        f64::from(o.x_m),
                        f64::from(o.y_m),
                        f64::from(o.theta_rad),
                    ),
                },
                v_mps: f64::from(o.v_mps),
                omega_radps: f64::from(o.omega_radps),
            });
        }
        if let Some(g) = f.gyro {
            self.gyro = Some(GyroInput {
                stamp_ns,
                yaw_rate_radps: f64::from(g.yaw_rate_radps),
            });
        }
        if let Some(s) = f.scan {
            self.scan = Some(LaserScanInput {
                stamp_ns,
                angle_min_rad: f64::from(s.angle_min_rad),
                angle_increment_rad: f64::from(s.angle_increment_rad),
                range_max_m: f64::from(s.range_max_m),
                ranges_m: s.ranges_m(),
                robot_from_laser: self.params.robot_from_laser,
            });
        }
        if let Some(s) = f.sonar {
            let mut readings = Vec::with_capacity(s.ranges_mm.len());
            for i in 0..s.ranges_mm.len() {
                let Some(m) = s.layout.mount(i) else {
                    if self.convert_log.allow(now_ns) {
                        warn!(transducer = i, "sonar reading without a mount: ignored");
                    }
                    continue;
                };
                let pose = Pose2::new(f64::from(m.x_m), f64::from(m.y_m), f64::from(m.theta_rad));
                readings.push((pose, s.range_m(i).unwrap_or(f32::INFINITY)));
            }
            self.sonar = Some(SonarInput {
                stamp_ns,
                readings,
                range_max_m: f64::from(s.range_max_m),
                beam_width_rad: f64::from(s.beam_width_rad),
            });
        }
        self.blobs.extend(f.blobs);
        // Taken every step; bounded anyway (newest kept).
        let excess = self
            .blobs
            .len()
            .saturating_sub(2 * meshslam_wire::msg::bus::MAX_BLOBS);
        self.blobs.drain(..excess);
        self.battery_pct = Some(f.battery_pct);
        if f.radio_links.is_some() {
            self.radio_links = f.radio_links;
        }
    }

    #[allow(clippy::cast_possible_truncation)]
    fn send_motion(&mut self, now_ns: u64, v_mps: f64, omega_radps: f64) {
        let request = MotionRequest {
            tick: self.last_tick,
            v_mps: v_mps.clamp(-10.0, 10.0) as f32,
            omega_radps: omega_radps.clamp(-20.0, 20.0) as f32,
        };
        self.seq += 1;
        let env = Envelope::new(NodeId::Robot(self.params.robot), self.seq, now_ns, request);
        match encode(&env) {
            Ok(bytes) => {
                if self.motion_tx.try_send(bytes).is_ok() {
                    bump(&self.counters.motion_sent);
                } else {
                    bump(&self.counters.motion_dropped);
                }
            }
            Err(err) => {
                bump(&self.counters.motion_dropped);
                if self.convert_log.allow(now_ns) {
                    warn!(%err, "motion request not encodable: dropped");
                }
            }
        }
    }
}

impl SensorDriver for BusDrive {
    fn name(&self) -> &'static str {
        "bus"
    }

    fn steerable(&self) -> bool {
        true
    }

    fn step(&mut self, now_ns: u64, motion: Motion) -> Result<(), DriveError> {
        while let Ok(env) = self.frames_rx.try_recv() {
            self.take_frame(env, now_ns);
        }
        let fresh = self
            .last_frame_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.params.stale_ns);
        if fresh && self.stale {
            info!(robot = %self.params.robot, "sensor bus live");
        } else if !fresh && !self.stale {
            let outages = bump(&self.counters.stale_outages);
            warn!(
                robot = %self.params.robot,
                stale_ms = self.params.stale_ns / 1_000_000,
                outages,
                "sensor bus stale: no frame, robot stopped"
            );
            // Old readings must not pass for new ones.
            self.odometry = None;
            self.gyro = None;
            self.scan = None;
            self.sonar = None;
            self.blobs.clear();
        }
        self.stale = !fresh;
        let (v, omega) = match motion {
            Motion::Twist { v_mps, omega_radps } if fresh => (v_mps, omega_radps),
            _ => (0.0, 0.0),
        };
        self.send_motion(now_ns, v, omega);
        Ok(())
    }

    fn odometry(&self) -> Option<OdometrySample> {
        self.odometry
    }

    fn gyro(&self) -> Option<GyroInput> {
        self.gyro
    }

    fn take_scan(&mut self) -> Result<Option<LaserScanInput>, DriveError> {
        Ok(self.scan.take())
    }

    fn take_sonar(&mut self) -> Option<SonarInput> {
        self.sonar.take()
    }

    fn take_blobs(&mut self) -> Vec<CameraBlob> {
        std::mem::take(&mut self.blobs)
    }

    fn battery_pct(&self) -> Option<f32> {
        self.battery_pct
    }

    fn take_radio_links(&mut self) -> Option<Vec<LinkSummary>> {
        self.radio_links.take()
    }
}
