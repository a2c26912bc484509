//! Counters of a running agent, shared with whoever started it (tests, the simulator).
//! Everything is lock-free except the per-peer table, which only the ingest task writes.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use meshslam_wire::RobotId;
use meshslam_wire::keys::Topic;

/// Live counters of one agent.
#[derive(Debug, Default)]
pub struct AgentStats {
    /// Set once the Zenoh session is open and every stream is declared.
    pub ready: AtomicBool,
    /// Messages this agent published, per stream.
    pub published_scans: AtomicU64,
    pub published_odom: AtomicU64,
    pub published_gyro: AtomicU64,
    pub published_poses: AtomicU64,
    pub published_status: AtomicU64,
    /// Publications that failed (encode or Zenoh error); each is also logged.
    pub publish_errors: AtomicU64,
    /// Inbound messages accepted (decoded, valid, sender matches key).
    pub received: AtomicU64,
    /// Inbound messages dropped because the bounded ingest queue was full.
    pub dropped: AtomicU64,
    /// Inbound messages that failed to decode, were oversize, or whose sender does not
    /// match the robot in the key.
    pub malformed: AtomicU64,
    /// Commands obeyed / rejected (bad, expired, while e-stopped).
    pub commands_applied: AtomicU64,
    pub commands_rejected: AtomicU64,
    /// Sub-map store: damaged entries quarantined at start, sub-maps it restored, and
    /// entries written since.
    pub store_quarantined: AtomicU64,
    pub store_restored: AtomicU64,
    pub store_written: std::sync::Arc<AtomicU64>,
    peers: Mutex<BTreeMap<(u16, TopicId), PeerCounters>>,
}

/// `Topic` without the `Hash`-only derive set, for the ordered per-peer table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct TopicId(u8);

impl From<Topic> for TopicId {
    fn from(topic: Topic) -> Self {
        TopicId(match topic {
            Topic::Scan => 0,
            Topic::Odom => 1,
            Topic::Gyro => 2,
            Topic::Sonar => 3,
            Topic::Pose => 4,
            Topic::Status => 5,
            Topic::Cmd => 6,
        })
    }
}

/// What this agent heard from one peer on one topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PeerCounters {
    pub messages: u64,
    /// Sequence numbers skipped between consecutive messages (lost on the way, or
    /// dropped by a queue).
    pub seq_gaps: u64,
    /// Messages whose sequence number was not above the newest one seen (duplicates
    /// delivered over two paths, reordering, or a restarted sender).
    pub not_newer: u64,
    pub last_seq: u64,
    /// Sender's stamp of the newest message and the local time it arrived.
    pub last_stamp_ns: u64,
    pub last_rx_ns: u64,
}

/// A plain copy of the counters.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StatsSnapshot {
    pub ready: bool,
    pub published_scans: u64,
    pub published_odom: u64,
    pub published_gyro: u64,
    pub published_poses: u64,
    pub published_status: u64,
    pub publish_errors: u64,
    pub received: u64,
    pub dropped: u64,
    pub malformed: u64,
    pub commands_applied: u64,
    pub commands_rejected: u64,
    pub store_quarantined: u64,
    pub store_restored: u64,
    pub store_written: u64,
}

impl AgentStats {
    pub fn snapshot(&self) -> StatsSnapshot {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        StatsSnapshot {
            ready: self.ready.load(Ordering::Acquire),
            published_scans: get(&self.published_scans),
            published_odom: get(&self.published_odom),
            published_gyro: get(&self.published_gyro),
            published_poses: get(&self.published_poses),
            published_status: get(&self.published_status),
            publish_errors: get(&self.publish_errors),
            received: get(&self.received),
            dropped: get(&self.dropped),
            malformed: get(&self.malformed),
            commands_applied: get(&self.commands_applied),
            commands_rejected: get(&self.commands_rejected),
            store_quarantined: get(&self.store_quarantined),
            store_restored: get(&self.store_restored),
            store_written: get(&self.store_written),
        }
    }

    /// What was heard from `robot` on `topic`, if anything.
    pub fn peer(&self, robot: RobotId, topic: Topic) -> Option<PeerCounters> {
        self.peers
            .lock()
            .ok()
            .and_then(|peers| peers.get(&(robot.0, topic.into())).copied())
    }

    /// Every robot heard on `topic`.
    pub fn peers_heard(&self, topic: Topic) -> Vec<RobotId> {
        let id = TopicId::from(topic);
        self.peers.lock().map_or_else(
            |_| Vec::new(),
            |peers| {
                peers
                    .keys()
                    .filter(|(_, t)| *t == id)
                    .map(|(r, _)| RobotId(*r))
                    .collect()
            },
        )
    }

    pub(crate) fn record_peer(
        &self,
        robot: RobotId,
        topic: Topic,
        seq: u64,
        stamp_ns: u64,
        rx_ns: u64,
    ) {
        if let Ok(mut peers) = self.peers.lock() {
            let entry = peers.entry((robot.0, topic.into())).or_default();
            if entry.messages > 0 {
                if seq > entry.last_seq + 1 {
                    entry.seq_gaps += seq - entry.last_seq - 1;
                } else if seq <= entry.last_seq {
                    entry.not_newer += 1;
                }
            }
            entry.messages += 1;
            entry.last_seq = seq;
            entry.last_stamp_ns = stamp_ns;
            entry.last_rx_ns = rx_ns;
        }
    }

    pub(crate) fn bump(counter: &AtomicU64) -> u64 {
        counter.fetch_add(1, Ordering::Relaxed) + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peer_table_counts_messages_and_gaps() {
        let stats = AgentStats::default();
        stats.record_peer(RobotId(2), Topic::Pose, 0, 10, 11);
        stats.record_peer(RobotId(2), Topic::Pose, 1, 20, 21);
        stats.record_peer(RobotId(2), Topic::Pose, 4, 30, 31);
        stats.record_peer(RobotId(3), Topic::Scan, 0, 30, 31);
        let p = stats.peer(RobotId(2), Topic::Pose).unwrap();
        assert_eq!((p.messages, p.seq_gaps, p.last_seq), (3, 2, 4));
        assert_eq!(stats.peers_heard(Topic::Pose), vec![RobotId(2)]);
        assert!(stats.peer(RobotId(2), Topic::Scan).is_none());
    }
}
