//! Quality of one radio link (from the simulator's radio model or a real radio).

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::ids::NodeId;
use crate::validate::{finite, in_range, non_negative};

/// The link between `a` and `b` (the key orders them as given).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkQuality {
    pub a: NodeId,
    pub b: NodeId,
    pub rssi_dbm: f32,
    /// Packet loss ratio, 0..=1.
    pub loss: f32,
    pub latency_ms: f32,
    pub rate_kbps: f32,
    pub up: bool,
}

impl Message for LinkQuality {
    const KIND: MessageKind = MessageKind::LinkQuality;

    fn validate(&self) -> Result<(), WireError> {
        if self.a == self.b {
            return Err(WireError::invalid("b", "a link joins two different nodes"));
        }
        finite("rssi_dbm", self.rssi_dbm)?;
        in_range("loss", self.loss, 0.0, 1.0)?;
        non_negative("latency_ms", self.latency_ms)?;
        non_negative("rate_kbps", self.rate_kbps)
    }
}
