//! Objects of interest (victims, hazards) marked on the map.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::ids::RobotId;
use crate::msg::pose::Frame;
use crate::validate::{covariance, finite, in_range};

/// Longest free-text note on an object of interest, in bytes.
pub const MAX_OOI_NOTE_BYTES: usize = 256;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum OoiKind {
    Victim,
    Hazard,
    Fire,
    Gas,
    BlockedPassage,
    Other,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum OoiStatus {
    /// Detected, not yet confirmed by an operator.
    Unconfirmed,
    Confirmed,
    /// Dealt with (victim rescued, hazard cleared) or dismissed.
    Resolved,
}

/// An object found by `robot`, numbered `id` by that robot (`(robot, id)` is unique).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectOfInterest {
    pub id: u32,
    pub robot: RobotId,
    pub x_m: f32,
    pub y_m: f32,
    /// Upper triangle of the 2x2 position covariance `[xx, xy, yy]` (m²).
    pub covariance: [f32; 3],
    pub frame: Frame,
    pub kind: OoiKind,
    pub status: OoiStatus,
    /// Detector confidence, 0..=1.
    pub confidence: f32,
    /// When it was first seen (sender's clock).
    pub first_seen_ns: u64,
    /// Operator's note, UTF-8, at most [`MAX_OOI_NOTE_BYTES`].
    pub note: String,
}

impl Message for ObjectOfInterest {
    const KIND: MessageKind = MessageKind::ObjectOfInterest;

    fn validate(&self) -> Result<(), WireError> {
        finite("x_m", self.x_m)?;
        finite("y_m", self.y_m)?;
        covariance("covariance", &self.covariance)?;
        in_range("confidence", self.confidence, 0.0, 1.0)?;
        if self.note.len() > MAX_OOI_NOTE_BYTES {
            return Err(WireError::invalid(
                "note",
                format!("{} bytes, at most {MAX_OOI_NOTE_BYTES}", self.note.len()),
            ));
        }
        Ok(())
    }
}
