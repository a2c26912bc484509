//! The mission observer: a Zenoh client that listens to every robot stream and to relay
//! telemetry and keeps per-robot delivery statistics (counts, bytes, sequence gaps,
//! one-way latency = arrival time - sender stamp; valid because every node of the
//! in-process mission shares this host's clock).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use meshslam_wire::keys::{self, ParsedKey, Topic};
use meshslam_wire::{
    Gyro, LaserScan, MissionId, Odometry, PoseEstimate, RelayTelemetry, Status, decode, peek_header,
};

/// What the observer saw from one robot.
#[derive(Debug, Clone, Default)]
pub struct RobotSeen {
    pub poses: u64,
    pub scans: u64,
    pub odom: u64,
    pub gyro: u64,
    pub status: u64,
    pub bytes: u64,
    pub malformed: u64,
    /// Sequence numbers skipped (per topic) between consecutive messages.
    pub seq_gaps: u64,
    pub latencies_ns: Vec<u64>,
    pub last_status: Option<Status>,
    last_seq: BTreeMap<&'static str, u64>,
}

/// Everything the observer saw.
#[derive(Debug, Default)]
pub struct Observed {
    pub robots: BTreeMap<u16, RobotSeen>,
    pub relay_telemetry: BTreeMap<u16, RelayTelemetry>,
    pub malformed_other: u64,
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Handles one sample (called from a Zenoh callback: short, no blocking work).
pub fn record(observed: &Mutex<Observed>, key: &str, bytes: &[u8]) {
    let rx_ns = now_ns();
    let Ok(mut o) = observed.lock() else {
        return;
    };
    match keys::parse(key) {
        Ok(ParsedKey::Robot { robot, topic, .. }) => {
            let seen = o.robots.entry(robot.0).or_default();
            let valid = match topic {
                Topic::Pose => decode::<PoseEstimate>(bytes).is_ok(),
                Topic::Scan => decode::<LaserScan>(bytes).is_ok(),
                Topic::Odom => decode::<Odometry>(bytes).is_ok(),
                Topic::Gyro => decode::<Gyro>(bytes).is_ok(),
                Topic::Status => match decode::<Status>(bytes) {
                    Ok(env) => {
                        seen.last_status = Some(env.payload);
                        true
                    }
                    Err(_) => false,
                },
                Topic::Sonar | Topic::Cmd => peek_header(bytes).is_ok(),
            };
            let header = peek_header(bytes);
            match (valid, header) {
                (true, Ok(h)) => {
                    match topic {
                        Topic::Pose => seen.poses += 1,
                        Topic::Scan => seen.scans += 1,
                        Topic::Odom => seen.odom += 1,
                        Topic::Gyro => seen.gyro += 1,
                        Topic::Status => seen.status += 1,
                        Topic::Sonar | Topic::Cmd => {}
                    }
                    seen.bytes += bytes.len() as u64;
                    if let Some(prev) = seen.last_seq.insert(topic.as_str(), h.seq)
                        && h.seq > prev + 1
                    {
                        seen.seq_gaps += h.seq - prev - 1;
                    }
                    seen.latencies_ns.push(rx_ns.saturating_sub(h.stamp_ns));
                }
                _ => seen.malformed += 1,
            }
        }
        Ok(ParsedKey::RelayTelemetry { relay, .. }) => match decode::<RelayTelemetry>(bytes) {
            Ok(env) => {
                o.relay_telemetry.insert(relay, env.payload);
            }
            Err(_) => o.malformed_other += 1,
        },
        _ => o.malformed_other += 1,
    }
}

/// Subscribes `session` to every robot stream and relay telemetry of `mission`.
pub async fn subscribe(
    session: &zenoh::Session,
    mission: &MissionId,
    observed: &Arc<Mutex<Observed>>,
) -> anyhow::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let mut subs = Vec::new();
    let mut exprs: Vec<String> = [
        Topic::Pose,
        Topic::Scan,
        Topic::Odom,
        Topic::Gyro,
        Topic::Status,
    ]
    .into_iter()
    .map(|t| keys::all_robots(mission, t))
    .collect();
    exprs.push(keys::all_relay_telemetry(mission));
    for expr in exprs {
        let o = observed.clone();
        let sub = session
            .declare_subscriber(expr)
            .callback(move |sample| {
                record(&o, sample.key_expr().as_str(), &sample.payload().to_bytes());
            })
            .await
            .map_err(|e| anyhow::anyhow!("observer subscription: {e}"))?;
        subs.push(sub);
    }
    Ok(subs)
}

/// The `q`-quantile (0..=1) of `values` (nearest rank), or `None` when empty.
pub fn quantile(values: &mut [u64], q: f64) -> Option<u64> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable();
    #[allow(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss
    )]
    let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
    Some(values[rank - 1])
}

#[cfg(test)]
mod tests {
    use meshslam_wire::{Envelope, Frame, NodeId, RobotId, encode};

    use super::*;

    #[test]
    fn quantiles_use_nearest_rank() {
        let mut v = vec![5, 1, 4, 2, 3];
        assert_eq!(quantile(&mut v, 0.5), Some(3));
        assert_eq!(quantile(&mut v, 0.99), Some(5));
        assert_eq!(quantile(&mut [], 0.5), None);
    }

    #[test]
    fn records_poses_gaps_and_garbage() {
        let mission = MissionId::new("m").unwrap();
        let key = keys::robot(&mission, RobotId(2), Topic::Pose);
        let pose = PoseEstimate {
            x_m: 0.0,
            y_m: 0.0,
            theta_rad: 0.0,
            covariance: [0.0; 6],
            frame: Frame::Local,
        };
        let observed = Mutex::new(Observed::default());
        for seq in [0, 1, 4] {
            let bytes = encode(&Envelope::new(NodeId::Robot(RobotId(2)), seq, 1, pose)).unwrap();
            record(&observed, &key, &bytes);
        }
        record(&observed, &key, b"garbage");
        let o = observed.lock().unwrap();
        let r = &o.robots[&2];
        assert_eq!((r.poses, r.seq_gaps, r.malformed), (3, 2, 1));
    }
}
