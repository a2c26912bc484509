//! Inbound traffic. Zenoh callbacks only check the size and `try_send` the raw bytes into a
//! bounded queue (never blocking Zenoh's receive threads); a full queue drops the message
//! and counts it. The agent loop decodes and validates what was queued: anything that fails to
//! decode, or whose envelope sender is not the robot named in the key, is counted as
//! malformed and logged at WARN (at most once a second, with the running count).

use std::sync::Arc;

use meshslam_wire::keys::{self, ParsedKey, Topic};
use meshslam_wire::{
    Envelope, Gyro, LaserScan, MAX_MESSAGE_BYTES, Message, NodeId, Odometry, PoseEstimate, RobotId,
    Status, WireError, decode,
};
use tokio::sync::mpsc;
use tracing::{trace, warn};
use zenoh::sample::Sample;

use crate::clock::Clock;
use crate::ratelimit::RateLimiter;
use crate::stats::AgentStats;

/// One raw inbound message.
#[derive(Debug)]
pub(crate) struct Inbound {
    pub key: String,
    pub bytes: Vec<u8>,
    pub rx_ns: u64,
}

/// Shared by the callbacks and the decode task of one agent.
#[derive(Debug)]
pub(crate) struct IngestShared {
    pub stats: Arc<AgentStats>,
    pub clock: Arc<dyn Clock>,
    pub own: RobotId,
    drop_log: RateLimiter,
    malformed_log: RateLimiter,
}

impl IngestShared {
    pub fn new(stats: Arc<AgentStats>, clock: Arc<dyn Clock>, own: RobotId) -> Self {
        Self {
            stats,
            clock,
            own,
            drop_log: RateLimiter::new(1_000_000_000),
            malformed_log: RateLimiter::new(1_000_000_000),
        }
    }

    pub fn malformed(&self, key: &str, reason: &dyn std::fmt::Display) {
        let total = AgentStats::bump(&self.stats.malformed);
        if self.malformed_log.allow(self.clock.now_ns()) {
            warn!(key, %reason, malformed_total = total, "discarded a malformed message");
        }
    }
}

/// The Zenoh callback for one subscription: size check, then `try_send`.
pub(crate) fn callback(
    tx: mpsc::Sender<Inbound>,
    shared: Arc<IngestShared>,
) -> impl Fn(Sample) + Send + Sync + 'static {
    move |sample: Sample| {
        let key = sample.key_expr().as_str();
        let len = sample.payload().len();
        if len > MAX_MESSAGE_BYTES {
            // Rejected before copying: a rogue publisher cannot make us allocate.
            shared.malformed(
                key,
                &WireError::Oversize {
                    len,
                    max: MAX_MESSAGE_BYTES,
                },
            );
            return;
        }
        let inbound = Inbound {
            key: key.to_owned(),
            bytes: sample.payload().to_bytes().into_owned(),
            rx_ns: shared.clock.now_ns(),
        };
        match tx.try_send(inbound) {
            Ok(()) => {}
            Err(mpsc::error::TrySendError::Full(msg)) => {
                let total = AgentStats::bump(&shared.stats.dropped);
                if shared.drop_log.allow(msg.rx_ns) {
                    warn!(
                        key = msg.key,
                        dropped_total = total,
                        "ingest queue full: dropped a message"
                    );
                }
            }
            // The agent is shutting down.
            Err(mpsc::error::TrySendError::Closed(_)) => {}
        }
    }
}

/// Decodes `bytes` as a `P` sent by `robot`.
fn decode_from<P: Message>(bytes: &[u8], robot: RobotId) -> Result<Envelope<P>, String> {
    let env = decode::<P>(bytes).map_err(|e| e.to_string())?;
    if env.sender != NodeId::Robot(robot) {
        return Err(format!(
            "sender {} publishes on robot-{robot}'s key",
            env.sender
        ));
    }
    Ok(env)
}

/// Checks one peer message on a robot stream key and records it; true when it is a
/// valid message of another robot (the caller hands it on).
pub(crate) fn handle_peer(shared: &IngestShared, msg: &Inbound) -> bool {
    let parsed = match keys::parse(&msg.key) {
        Ok(p) => p,
        Err(err) => {
            shared.malformed(&msg.key, &err);
            return false;
        }
    };
    let ParsedKey::Robot { robot, topic, .. } = parsed else {
        shared.malformed(&msg.key, &"not a robot stream key");
        return false;
    };
    if robot == shared.own {
        return false;
    }
    let header = match topic {
        Topic::Pose => decode_from::<PoseEstimate>(&msg.bytes, robot).map(|e| e.header()),
        Topic::Scan => decode_from::<LaserScan>(&msg.bytes, robot).map(|e| e.header()),
        Topic::Odom => decode_from::<Odometry>(&msg.bytes, robot).map(|e| e.header()),
        Topic::Gyro => decode_from::<Gyro>(&msg.bytes, robot).map(|e| e.header()),
        Topic::Status => decode_from::<Status>(&msg.bytes, robot).map(|e| e.header()),
        // Not subscribed by this agent; decode the envelope only.
        Topic::Sonar | Topic::Cmd => {
            meshslam_wire::peek_header(&msg.bytes).map_err(|e| e.to_string())
        }
    };
    match header {
        Ok(h) => {
            AgentStats::bump(&shared.stats.received);
            shared
                .stats
                .record_peer(robot, topic, h.seq, h.stamp_ns, msg.rx_ns);
            trace!(key = msg.key, seq = h.seq, "peer message");
            true
        }
        Err(reason) => {
            shared.malformed(&msg.key, &reason);
            false
        }
    }
}
