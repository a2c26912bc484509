//! Receiver-side sequence tracking: loss, duplicates, reordering and sender restarts from
//! the envelope's `(sender, kind, seq)`.
//!
//! A sender numbers each of its streams (one per message kind) 0, 1, 2, ... A receiver
//! feeds every header it accepts to [`SeqTracker::observe`] and counts the events.
//! Duplicates are found within a 64-message window (the anti-replay window of RFC 4303).
//! A restart is told from a late or duplicate message by the stamp: a number at or below
//! the newest one but with a *newer* stamp can only come from a restarted counter (a
//! sender's stamps grow with its sequence numbers).

use std::collections::HashMap;

use crate::envelope::{Header, MessageKind};
use crate::ids::NodeId;

/// How far behind the newest message a duplicate or late arrival is still recognised.
pub const SEQ_WINDOW: u64 = 64;

/// What one header means for its stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The first message seen from this stream.
    First,
    /// The next message in order.
    InOrder,
    /// `missed` messages were skipped (lost, or still in flight: see `Late`).
    Gap { missed: u64 },
    /// An older message not seen before arrived out of order (it was counted in a gap).
    Late,
    /// A message already seen (a re-send or a duplicated path).
    Duplicate,
    /// The number went back but the stamp went forward: the sender restarted its counter.
    Restarted,
    /// Older than the window and not newer in time: cannot tell a late message from a
    /// duplicate, so drop it.
    Stale,
    /// The tracker is full (more streams than its capacity): this stream is not tracked.
    Untracked,
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    highest: u64,
    highest_stamp_ns: u64,
    /// Bit i set = `highest - i` was seen (bit 0 is `highest` itself).
    seen: u64,
}

impl Stream {
    fn start(header: &Header) -> Self {
        Self {
            highest: header.seq,
            highest_stamp_ns: header.stamp_ns,
            seen: 1,
        }
    }
}

/// Tracks the sequence numbers of a bounded number of `(sender, kind)` streams.
#[derive(Debug, Clone)]
pub struct SeqTracker {
    streams: HashMap<(NodeId, MessageKind), Stream>,
    capacity: usize,
}

impl SeqTracker {
    /// A tracker for at most `capacity` streams (memory stays bounded whatever arrives).
    pub fn new(capacity: usize) -> Self {
        Self {
            streams: HashMap::new(),
            capacity,
        }
    }

    pub fn len(&self) -> usize {
        self.streams.len()
    }

    pub fn is_empty(&self) -> bool {
        self.streams.is_empty()
    }

    /// Forgets a sender (e.g. when its liveliness token goes away).
    pub fn forget(&mut self, sender: NodeId) {
        self.streams.retain(|(s, _), _| *s != sender);
    }

    pub fn observe(&mut self, header: &Header) -> SeqEvent {
        let key = (header.sender, header.kind);
        let seq = header.seq;
        let Some(s) = self.streams.get_mut(&key) else {
            if self.streams.len() >= self.capacity {
                return SeqEvent::Untracked;
            }
            self.streams.insert(key, Stream::start(header));
            return SeqEvent::First;
        };
        if seq > s.highest {
            let ahead = seq - s.highest;
            s.seen = if ahead >= SEQ_WINDOW {
                1
            } else {
                (s.seen << ahead) | 1
            };
            s.highest = seq;
            s.highest_stamp_ns = header.stamp_ns;
            if ahead == 1 {
                SeqEvent::InOrder
            } else {
                SeqEvent::Gap { missed: ahead - 1 }
            }
        } else {
            let behind = s.highest - seq;
            if header.stamp_ns > s.highest_stamp_ns {
                *s = Stream::start(header);
                SeqEvent::Restarted
            } else if behind >= SEQ_WINDOW {
                SeqEvent::Stale
            } else if s.seen & (1 << behind) != 0 {
                SeqEvent::Duplicate
            } else {
                s.seen |= 1 << behind;
                SeqEvent::Late
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ids::RobotId;

    /// A header whose stamp grows with the sequence number, as a sender's does.
    fn h(kind: MessageKind, seq: u64) -> Header {
        at(kind, seq, seq.saturating_mul(100))
    }

    fn at(kind: MessageKind, seq: u64, stamp_ns: u64) -> Header {
        Header {
            version: crate::PROTOCOL_VERSION,
            kind,
            sender: NodeId::Robot(RobotId(1)),
            seq,
            stamp_ns,
        }
    }

    #[test]
    fn classifies_every_case() {
        let mut t = SeqTracker::new(8);
        let scan = MessageKind::LaserScan;
        assert_eq!(t.observe(&h(scan, 10)), SeqEvent::First);
        assert_eq!(t.observe(&h(scan, 11)), SeqEvent::InOrder);
        assert_eq!(t.observe(&h(scan, 15)), SeqEvent::Gap { missed: 3 });
        assert_eq!(t.observe(&h(scan, 13)), SeqEvent::Late);
        assert_eq!(t.observe(&h(scan, 13)), SeqEvent::Duplicate);
        assert_eq!(t.observe(&h(scan, 15)), SeqEvent::Duplicate);
        assert_eq!(t.observe(&h(scan, 11)), SeqEvent::Duplicate);
        assert_eq!(t.observe(&h(scan, 12)), SeqEvent::Late);
        // Another kind from the same sender is its own stream.
        assert_eq!(t.observe(&h(MessageKind::Odometry, 0)), SeqEvent::First);
        // A jump far ahead clears the window; an old number with an old stamp is stale.
        assert_eq!(t.observe(&h(scan, 1000)), SeqEvent::Gap { missed: 984 });
        assert_eq!(t.observe(&h(scan, 900)), SeqEvent::Stale);
        // The sender restarts: numbers from 0 again, stamps newer.
        assert_eq!(t.observe(&at(scan, 0, 200_000)), SeqEvent::Restarted);
        assert_eq!(t.observe(&at(scan, 1, 200_100)), SeqEvent::InOrder);
        // A restart soon after the previous one, inside the window, is still a restart.
        assert_eq!(t.observe(&at(scan, 0, 300_000)), SeqEvent::Restarted);
        assert_eq!(t.observe(&at(scan, 0, 300_000)), SeqEvent::Duplicate);
        assert_eq!(t.len(), 2);
        t.forget(NodeId::Robot(RobotId(1)));
        assert!(t.is_empty());
    }

    #[test]
    fn capacity_is_a_hard_bound() {
        let mut t = SeqTracker::new(1);
        assert_eq!(t.observe(&h(MessageKind::Gyro, 0)), SeqEvent::First);
        assert_eq!(t.observe(&h(MessageKind::Sonar, 0)), SeqEvent::Untracked);
        assert_eq!(t.len(), 1);
    }

    #[test]
    fn extreme_numbers_do_not_overflow() {
        let mut t = SeqTracker::new(4);
        let g = MessageKind::Gyro;
        assert_eq!(t.observe(&at(g, u64::MAX - 1, 5)), SeqEvent::First);
        assert_eq!(t.observe(&at(g, u64::MAX, 6)), SeqEvent::InOrder);
        assert_eq!(t.observe(&at(g, 0, 7)), SeqEvent::Restarted);
        assert_eq!(
            t.observe(&at(g, u64::MAX, 8)),
            SeqEvent::Gap {
                missed: u64::MAX - 1
            }
        );
        assert_eq!(t.observe(&at(g, 0, 8)), SeqEvent::Stale);
    }
}
