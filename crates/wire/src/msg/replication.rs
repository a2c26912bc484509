//! Sub-map replication (anti-entropy) and the operator's say over the global map.
//!
//! Every robot gossips a compact [`SubmapIndex`] of the finished sub-maps it holds (per
//! producing robot: ranges of sub-map seqs, plus a digest of the whole set) on
//! `repl/<robot>/index`. A node that sees seqs it lacks asks one holder for them with a
//! [`SubmapRequest`] on the holder's `repl/<holder>/request`; the holder answers with the
//! ordinary [`crate::SubmapChunk`]s on `robot/<producer>/submap/<seq>` (content-hashed, so
//! who served a chunk does not matter and a duplicate is recognised). The index also says
//! whether its sender may be master and whom it follows (the console's "who and why").
//! The console rejects or restores an inter-robot constraint with a
//! [`ConstraintDecision`] on `map/decision`.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::ids::RobotId;
use crate::msg::submap::SubmapId;
use crate::validate::max_len;

/// Most producing robots one index lists.
pub const MAX_INDEX_ROBOTS: usize = 256;
/// Most seq ranges per producing robot in one index (gaps beyond it are summarised by
/// the digest and fetched once the ranges in front are filled).
pub const MAX_INDEX_RANGES: usize = 64;
/// Most sub-maps one request asks for (bounds what one request makes the holder send).
pub const MAX_REQUEST_SUBMAPS: usize = 16;
/// Most candidate robots an index names.
pub const MAX_CANDIDATES: usize = 256;

/// An inclusive range of sub-map seqs, `first <= last`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SeqRange {
    pub first: u32,
    pub last: u32,
}

impl SeqRange {
    pub fn contains(&self, seq: u32) -> bool {
        self.first <= seq && seq <= self.last
    }
}

/// The sub-maps one producing robot has that the sender holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct HeldRanges {
    pub robot: RobotId,
    /// Sorted, disjoint, non-adjacent ranges.
    pub ranges: Vec<SeqRange>,
}

/// What the sender holds and how it sees the election. Published periodically.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SubmapIndex {
    /// Sorted by robot, each robot once.
    pub held: Vec<HeldRanges>,
    /// Number of sub-maps held.
    pub count: u32,
    /// First 8 bytes of SHA-256 over the sorted `(robot, seq, content hash)` of every held
    /// sub-map: two nodes with the same digest hold the same set.
    pub set_digest: [u8; 8],
    /// The sender may be elected master.
    pub may_be_master: bool,
    /// The master the sender follows (itself when it is master), if any.
    pub master: Option<RobotId>,
    /// The live master-eligible robots the sender saw when it chose `master` (sorted):
    /// the master is the lowest of them.
    pub candidates: Vec<RobotId>,
}

impl SubmapIndex {
    /// Whether the index lists `id`.
    pub fn lists(&self, id: SubmapId) -> bool {
        self.held
            .iter()
            .find(|h| h.robot == id.robot)
            .is_some_and(|h| h.ranges.iter().any(|r| r.contains(id.seq)))
    }
}

impl Message for SubmapIndex {
    const KIND: MessageKind = MessageKind::SubmapIndex;

    fn validate(&self) -> Result<(), WireError> {
        max_len("held", self.held.len(), MAX_INDEX_ROBOTS)?;
        max_len("candidates", self.candidates.len(), MAX_CANDIDATES)?;
        if self.held.windows(2).any(|w| w[0].robot >= w[1].robot) {
            return Err(WireError::invalid("held", "robots not strictly sorted"));
        }
        if self.candidates.windows(2).any(|w| w[0] >= w[1]) {
            return Err(WireError::invalid("candidates", "not strictly sorted"));
        }
        for h in &self.held {
            max_len("held.ranges", h.ranges.len(), MAX_INDEX_RANGES)?;
            if h.ranges.iter().any(|r| r.first > r.last) {
                return Err(WireError::invalid("held.ranges", "first > last"));
            }
            // Sorted, disjoint and not adjacent (adjacent ranges are one range).
            if h.ranges
                .windows(2)
                .any(|w| u64::from(w[0].last) + 1 >= u64::from(w[1].first))
            {
                return Err(WireError::invalid(
                    "held.ranges",
                    "not sorted, overlapping or adjacent",
                ));
            }
        }
        Ok(())
    }
}

/// One sub-map asked for: every chunk (`chunks` empty) or just the listed ones.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SubmapWant {
    pub submap: SubmapId,
    /// Sorted, distinct chunk indices; empty for all.
    pub chunks: Vec<u16>,
}

/// Sent to one holder (the key names it): "send me these". The holder answers with
/// chunks; the asker retries (possibly from another holder) what does not arrive.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SubmapRequest {
    pub wants: Vec<SubmapWant>,
}

impl Message for SubmapRequest {
    const KIND: MessageKind = MessageKind::SubmapRequest;

    fn validate(&self) -> Result<(), WireError> {
        if self.wants.is_empty() {
            return Err(WireError::invalid("wants", "empty request"));
        }
        max_len("wants", self.wants.len(), MAX_REQUEST_SUBMAPS)?;
        for w in &self.wants {
            max_len("wants.chunks", w.chunks.len(), usize::from(u16::MAX))?;
            if w.chunks.windows(2).any(|c| c[0] >= c[1]) {
                return Err(WireError::invalid(
                    "wants.chunks",
                    "not strictly sorted (sorted, distinct)",
                ));
            }
        }
        if self.wants.windows(2).any(|w| w[0].submap >= w[1].submap) {
            return Err(WireError::invalid(
                "wants",
                "sub-maps not strictly sorted (sorted, distinct)",
            ));
        }
        Ok(())
    }
}

/// The operator rejects (or restores) the inter-robot constraint between sub-maps `a` and
/// `b` (`a < b`, different robots). The master applies it; the version changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConstraintDecision {
    pub a: SubmapId,
    pub b: SubmapId,
    /// `true`: keep it out of the map; `false`: let it back in.
    pub reject: bool,
}

impl Message for ConstraintDecision {
    const KIND: MessageKind = MessageKind::ConstraintDecision;

    fn validate(&self) -> Result<(), WireError> {
        if self.a >= self.b || self.a.robot == self.b.robot {
            return Err(WireError::invalid(
                "a",
                "must be a < b and of different robots",
            ));
        }
        Ok(())
    }
}
