//! The simulator's end of the sensor bus: a Zenoh router session of its own (never
//! impaired) that publishes each robot's [`SensorFrame`] on `bus/robot/<id>/sensors` and
//! takes the agents' [`MotionRequest`]s from `bus/robot/*/motion`.
//!
//! The newest request per robot is kept (a bounded slot, not a queue); a robot whose
//! agent has not been heard for the motion timeout stands still. Requests that do not
//! decode, or whose sender is not the robot of the key, are counted and logged (rate
//! limited), never applied.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use anyhow::Context;
use meshslam_agent::clock::Clock;
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use meshslam_wire::keys::{self, ParsedKey};
use meshslam_wire::{Envelope, MissionId, MotionRequest, NodeId, RobotId, SensorFrame};
use meshslam_wire::{decode, encode};
use serde::Serialize;
use tracing::warn;
use zenoh::Session;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;

use crate::robot::VelocityCommand;

/// The newest motion request of one robot and when it arrived (mission clock).
#[derive(Debug, Clone, Copy)]
struct Heard {
    request: MotionRequest,
    at_ns: u64,
}

#[derive(Debug, Default)]
struct Counters {
    motion_received: AtomicU64,
    motion_malformed: AtomicU64,
    frames_sent: AtomicU64,
    frame_errors: AtomicU64,
}

/// What the bus carried.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct BusStats {
    pub frames_sent: u64,
    /// Frames that could not be encoded or published.
    pub frame_errors: u64,
    pub motion_received: u64,
    pub motion_malformed: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct BusServer {
    session: Session,
    mission: MissionId,
    publishers: Vec<Publisher<'static>>,
    heard: Arc<Mutex<Vec<Option<Heard>>>>,
    counters: Arc<Counters>,
    _subscriber: Subscriber<()>,
    seq: u64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl BusServer {
    /// Opens the bus router listening on `listen` (e.g. `tcp/127.0.0.1:0`) for robots
    /// `1..=robots` of `mission`.
    pub async fn open(
        listen: &str,
        mission: &MissionId,
        robots: u16,
        clock: Arc<dyn Clock>,
    ) -> anyhow::Result<Self> {
        let mesh = MeshConfig {
            listen: vec![listen.to_owned()],
            connect: Vec::new(),
            multicast_scouting: false,
            gossip_scouting: false,
            region_name: Some("sim-bus".into()),
            ..MeshConfig::default()
        };
        let session = open_session(&mesh, MeshMode::Router, "sim-bus")
            .await
            .context("open the sensor bus session")?;
        let heard = Arc::new(Mutex::new(vec![None; usize::from(robots)]));
        let counters = Arc::new(Counters::default());
        let (cb_heard, cb_counters) = (heard.clone(), counters.clone());
        let bad_log = meshslam_agent::ratelimit::RateLimiter::new(5_000_000_000);
        let subscriber = session
            .declare_subscriber(keys::bus_all_motion(mission))
            .callback(move |sample: Sample| {
                let now_ns = clock.now_ns();
                let robot = match keys::parse(sample.key_expr().as_str()) {
                    Ok(ParsedKey::BusMotion { robot, .. }) => robot,
                    _ => RobotId(0),
                };
                let bytes = sample.payload().to_bytes();
                let env = match decode::<MotionRequest>(&bytes) {
                    Ok(env) if env.sender == NodeId::Robot(robot) => env,
                    other => {
                        let total =
                            cb_counters.motion_malformed.fetch_add(1, Ordering::Relaxed) + 1;
                        if bad_log.allow(now_ns.max(1)) {
                            let why = match other {
                                Ok(env) => format!("sender {} on robot {robot}'s key", env.sender),
                                Err(err) => err.to_string(),
                            };
                            warn!(
                                key = sample.key_expr().as_str(),
                                why,
                                malformed_total = total,
                                "motion request ignored"
                            );
                        }
                        return;
                    }
                };
                let mut heard = lock(&cb_heard);
                if let Some(slot) = usize::from(robot.0)
                    .checked_sub(1)
                    .and_then(|i| heard.get_mut(i))
                {
                    *slot = Some(Heard {
                        request: env.payload,
                        at_ns: now_ns,
                    });
                    cb_counters.motion_received.fetch_add(1, Ordering::Relaxed);
                } else {
                    cb_counters.motion_malformed.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("declare the motion subscriber: {e}"))?;
        let mut publishers = Vec::with_capacity(usize::from(robots));
        for r in 1..=robots {
            publishers.push(
                session
                    .declare_publisher(keys::bus_sensors(mission, RobotId(r)))
                    .congestion_control(CongestionControl::Drop)
                    .priority(Priority::Data)
                    .await
                    .map_err(|e| anyhow::anyhow!("declare the sensor publisher: {e}"))?,
            );
        }
        Ok(Self {
            session,
            mission: mission.clone(),
            publishers,
            heard,
            counters,
            _subscriber: subscriber,
            seq: 0,
        })
    }

    /// Where agents dial the bus (the listening locators, e.g. `tcp/127.0.0.1:40123`).
    pub async fn endpoints(&self) -> Vec<String> {
        self.session
            .info()
            .locators()
            .await
            .iter()
            .map(ToString::to_string)
            .collect()
    }

    pub fn mission(&self) -> &MissionId {
        &self.mission
    }

    /// Publishes robot `index`'s (0-based) frame stamped `stamp_ns` (simulated time).
    pub async fn publish(&mut self, index: usize, frame: SensorFrame, stamp_ns: u64) {
        self.seq += 1;
        let env = Envelope::new(NodeId::Simulator, self.seq, stamp_ns, frame);
        let result = match (encode(&env), self.publishers.get(index)) {
            (Ok(bytes), Some(p)) => p.put(bytes).await.map_err(|e| e.to_string()),
            (Err(err), _) => Err(err.to_string()),
            (_, None) => Err(format!("no robot {}", index + 1)),
        };
        match result {
            Ok(()) => {
                self.counters.frames_sent.fetch_add(1, Ordering::Relaxed);
            }
            Err(err) => {
                let total = self.counters.frame_errors.fetch_add(1, Ordering::Relaxed) + 1;
                if total == 1 || total.is_power_of_two() {
                    warn!(robot = index + 1, %err, frame_errors = total, "sensor frame not sent");
                }
            }
        }
    }

    /// Each robot's wheel command at `now_ns`: its newest request, or standing still when
    /// none came within `timeout_ns`.
    pub fn commands(&self, now_ns: u64, timeout_ns: u64) -> Vec<VelocityCommand> {
        lock(&self.heard)
            .iter()
            .map(|h| match h {
                Some(h) if now_ns.saturating_sub(h.at_ns) <= timeout_ns => VelocityCommand {
                    v_mps: f64::from(h.request.v_mps),
                    omega_radps: f64::from(h.request.omega_radps),
                },
                _ => VelocityCommand::default(),
            })
            .collect()
    }

    /// Whether every robot's agent has sent a motion request.
    pub fn heard_all(&self) -> bool {
        lock(&self.heard).iter().all(Option::is_some)
    }

    /// The robots (numbered from 1) whose agents have answered on the bus.
    pub fn heard_robots(&self) -> Vec<usize> {
        lock(&self.heard)
            .iter()
            .enumerate()
            .filter_map(|(i, h)| h.is_some().then_some(i + 1))
            .collect()
    }

    pub fn stats(&self) -> BusStats {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        BusStats {
            frames_sent: g(&self.counters.frames_sent),
            frame_errors: g(&self.counters.frame_errors),
            motion_received: g(&self.counters.motion_received),
            motion_malformed: g(&self.counters.motion_malformed),
        }
    }

    pub async fn close(self) {
        if let Err(err) = self.session.close().await {
            warn!(%err, "closing the sensor bus session failed");
        }
    }
}
