//! Issue 4's cooperative mode: all five MR.CLAM robots replayed in one process in global
//! time order, sharing their landmark maps through a simulated mesh.
//!
//! Every `period_s` of log time each robot publishes its own landmark map (most probable
//! particle, own observations only) as a [`LandmarkMap`] envelope on its
//! `robot/<id>/landmarks` key; the bytes are really encoded, counted, dropped with the
//! seeded `loss` probability per receiver, and decoded (with every check of the wire
//! crate) by each receiver, which keeps the newest snapshot per sender
//! ([`RemoteLandmarks`]) and hands the combined estimates to its filter
//! ([`meshslam_slam::landmark::FastSlam::set_external_landmarks`]). MR.CLAM robots all start
//! at their ground-truth poses, so every robot's map frame is the ground-truth frame and
//! the shared landmarks need no alignment. Detections of other robots stay unused.
//!
//! Deterministic: the filters' seeds are those of the single-robot runs, events are taken
//! in (stamp, robot) order and the loss draws come from one seeded stream; with no message
//! delivered (`loss = 1`) every robot's result is byte-identical to its run alone.

use anyhow::Context as _;
use meshslam_slam::landmark::{
    FusionRule, LandmarkEstimate, LandmarkSlamOptions, Received, RemoteLandmarks,
};
use meshslam_wire::keys::{self, ParsedKey};
use meshslam_wire::{
    Envelope, Frame, LandmarkMap, MissionId, NodeId, RobotId, SharedLandmark, decode, encode,
};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::robot::{Replay, RobotRun};
use crate::dataset::mrclam::MrclamDataset;

/// The key expressions' mission name in the simulated mesh.
pub const MISSION: &str = "mrclam";

/// How the robots exchange landmarks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ExchangeOptions {
    /// Log time between two publications of a robot's map.
    pub period_s: f64,
    /// Probability that one receiver misses one message (seeded draws).
    pub loss_fraction: f64,
    pub fusion: FusionRule,
}

impl Default for ExchangeOptions {
    fn default() -> Self {
        Self {
            period_s: 1.0,
            loss_fraction: 0.0,
            fusion: FusionRule::CovarianceIntersection,
        }
    }
}

/// What one robot sent and received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RobotTraffic {
    pub robot: u32,
    /// Publications (one envelope each, to every other robot).
    pub messages_sent: u64,
    /// Encoded envelope bytes published (each publication counted once).
    pub bytes_sent: u64,
    pub messages_received: u64,
    pub bytes_received: u64,
    /// Messages meant for this robot and dropped by the loss model.
    pub messages_lost: u64,
    /// Messages the wire crate refused, or whose key and sender disagree (never expected).
    pub decode_errors: u64,
    /// Messages not newer than the sender's snapshot already held (ignored).
    pub stale: u64,
    /// Landmarks of the last snapshot received from each other robot, summed.
    pub landmarks_held: u64,
}

/// The cooperative run.
#[derive(Debug, Clone, Serialize)]
pub struct TogetherRun {
    pub exchange: ExchangeOptions,
    pub robots: Vec<RobotRun>,
    pub traffic: Vec<RobotTraffic>,
    pub exchanges: u64,
}

/// Checks the options.
///
/// # Errors
/// A non-positive period or a loss outside [0, 1].
pub fn validate(exchange: &ExchangeOptions) -> anyhow::Result<()> {
    anyhow::ensure!(
        exchange.period_s.is_finite() && exchange.period_s >= 0.01,
        "--exchange-period-s must be at least 0.01 s, not {}",
        exchange.period_s
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&exchange.loss_fraction),
        "--loss must be within 0..=1, not {}",
        exchange.loss_fraction
    );
    Ok(())
}

/// The own map as a message; an estimate whose covariance does not survive rounding to
/// `f32` as positive definite is left out (counted by the caller).
fn to_wire(entries: &[meshslam_slam::landmark::LandmarkMapEntry]) -> LandmarkMap {
    let landmarks = entries
        .iter()
        .map(|e| SharedLandmark {
            id: e.landmark_id,
            x_m: e.estimate.mean_m.x as f32,
            y_m: e.estimate.mean_m.y as f32,
            covariance_m2: e.estimate.covariance_upper_m2().map(|v| v as f32),
            observations: e.estimate.num_observations.max(1),
        })
        .filter(|l| {
            let [xx, xy, yy] = l.covariance_m2.map(f64::from);
            l.x_m.is_finite()
                && l.y_m.is_finite()
                && xx > 0.0
                && yy > 0.0
                && xx * yy - xy * xy > 0.0
        })
        .collect();
    LandmarkMap {
        frame: Frame::Local,
        landmarks,
    }
}

fn from_wire(l: &SharedLandmark) -> (u32, LandmarkEstimate) {
    (
        l.id,
        LandmarkEstimate::from_parts(
            f64::from(l.x_m),
            f64::from(l.y_m),
            l.covariance_m2.map(f64::from),
            l.observations,
        ),
    )
}

/// A publication in flight: key, encoded envelope.
struct Publication {
    sender: usize,
    key: String,
    bytes: Vec<u8>,
}

/// Runs every robot of `dataset` together (see the module docs).
///
/// # Errors
/// Invalid options, a robot that cannot start, a filter error, an encode error.
pub fn run_together(
    dataset: &MrclamDataset,
    options: &LandmarkSlamOptions,
    seed: u64,
    exchange: &ExchangeOptions,
) -> anyhow::Result<TogetherRun> {
    validate(exchange)?;
    let mission = MissionId::new(MISSION).context("mission name")?;
    let mut replays = dataset
        .robots
        .iter()
        .map(|r| {
            Replay::new(dataset, r, options, seed).with_context(|| format!("robot {}", r.robot))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut remote: Vec<RemoteLandmarks> = replays.iter().map(|_| RemoteLandmarks::new()).collect();
    let mut traffic: Vec<RobotTraffic> = replays
        .iter()
        .map(|r| RobotTraffic {
            robot: r.robot(),
            ..RobotTraffic::default()
        })
        .collect();
    let mut seqs = vec![0u64; replays.len()];
    let mut loss_rng = ChaCha8Rng::seed_from_u64(seed);
    loss_rng.set_stream(0x4c4d_5348); // "LMSH": not a filter's stream
    let period_ns = (exchange.period_s * 1e9).round() as u64;
    let t0 = replays
        .iter()
        .map(Replay::first_stamp_ns)
        .min()
        .context("no robots")?;
    let mut next_exchange_ns = t0 + period_ns;
    let mut exchanges = 0u64;
    let gate_sq = options.gate_mahalanobis_sq;
    loop {
        // Next event over all robots, ties in robot order.
        let next = replays
            .iter()
            .enumerate()
            .filter_map(|(k, r)| r.next_stamp_ns().map(|s| (s, k)))
            .min();
        let Some((stamp_ns, k)) = next else {
            break;
        };
        if next_exchange_ns > stamp_ns {
            replays[k].step()?;
            continue;
        }
        // Exchange: everything before `next_exchange_ns` has been fed.
        let now_ns = next_exchange_ns;
        next_exchange_ns += period_ns;
        exchanges += 1;
        let mut publications = Vec::new();
        for (k, replay) in replays.iter().enumerate() {
            if replay.first_stamp_ns() > now_ns {
                continue;
            }
            let own = replay.slam.landmarks();
            if own.is_empty() {
                continue;
            }
            let robot = RobotId(u16::try_from(replay.robot()).context("robot id")?);
            let env = Envelope::new(NodeId::Robot(robot), seqs[k], now_ns, to_wire(&own));
            seqs[k] += 1;
            let bytes = encode(&env).with_context(|| format!("robot {robot}: landmark map"))?;
            traffic[k].messages_sent += 1;
            traffic[k].bytes_sent += bytes.len() as u64;
            publications.push(Publication {
                sender: k,
                key: keys::landmark_map(&mission, robot),
                bytes,
            });
        }
        let mut changed = vec![false; replays.len()];
        for publication in &publications {
            for (q, receiver) in remote.iter_mut().enumerate() {
                if q == publication.sender {
                    continue;
                }
                if exchange.loss_fraction > 0.0 && loss_rng.random::<f64>() < exchange.loss_fraction
                {
                    traffic[q].messages_lost += 1;
                    continue;
                }
                traffic[q].messages_received += 1;
                traffic[q].bytes_received += publication.bytes.len() as u64;
                let accepted = match (
                    keys::parse(&publication.key),
                    decode::<LandmarkMap>(&publication.bytes),
                ) {
                    (Ok(ParsedKey::LandmarkMap { robot, .. }), Ok(env))
                        if env.sender == NodeId::Robot(robot) =>
                    {
                        Some(env)
                    }
                    (key, env) => {
                        tracing::warn!(
                            key = %publication.key,
                            ?key,
                            error = ?env.err(),
                            "landmark map refused"
                        );
                        None
                    }
                };
                let Some(env) = accepted else {
                    traffic[q].decode_errors += 1;
                    continue;
                };
                let NodeId::Robot(sender) = env.sender else {
                    continue;
                };
                let landmarks = env.payload.landmarks.iter().map(from_wire);
                match receiver.receive(u32::from(sender.0), env.stamp_ns, landmarks) {
                    Received::Accepted { .. } => changed[q] = true,
                    Received::Stale => traffic[q].stale += 1,
                }
            }
        }
        for (q, replay) in replays.iter_mut().enumerate() {
            if changed[q] {
                let combined = remote[q].combined(exchange.fusion, gate_sq);
                replay
                    .slam
                    .set_external_landmarks(&combined, exchange.fusion);
            }
        }
    }
    let robots: Vec<RobotRun> = replays.into_iter().map(Replay::finish).collect();
    for (t, r) in traffic.iter_mut().zip(&remote) {
        t.landmarks_held = r.held_landmarks() as u64;
    }
    Ok(TogetherRun {
        exchange: *exchange,
        robots,
        traffic,
        exchanges,
    })
}
