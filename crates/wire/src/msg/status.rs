//! A node's periodic status.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::ids::NodeId;
use crate::validate::{finite, in_range, max_len};

/// Most links a status may summarise.
pub const MAX_LINK_SUMMARIES: usize = 64;

/// What the robot is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Mode {
    Idle,
    Exploring,
    Paused,
    ReturningHome,
    GoingTo,
    /// Driven by a live teleop command.
    Teleop,
    /// Stopped by an e-stop until a `ClearEStop`.
    EStopped,
    /// Something is broken (sensor lost, ...): see the agent's log.
    Fault,
}

/// The robot's part in the mapping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RobotRole {
    /// Builds sub-maps and shares them.
    Follower,
    /// Also merges everyone's sub-maps into the global map of its partition.
    Master,
}

/// One link as its sender sees it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkSummary {
    pub peer: NodeId,
    pub rssi_dbm: f32,
    /// Packet loss ratio, 0..=1.
    pub loss: f32,
    pub up: bool,
}

/// Checks a list of link summaries (at most [`MAX_LINK_SUMMARIES`], finite RSSI, loss in
/// 0..=1); `field` names the list in the error.
pub(crate) fn validate_links(field: &'static str, links: &[LinkSummary]) -> Result<(), WireError> {
    max_len(field, links.len(), MAX_LINK_SUMMARIES)?;
    for l in links {
        finite(field, l.rssi_dbm)?;
        in_range(field, l.loss, 0.0, 1.0)?;
    }
    Ok(())
}

/// A global map version as a node knows it (the digest every node must agree on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct MapVersion {
    pub version: u64,
    pub digest: [u8; 32],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Battery charge, 0..=100 %.
    pub battery_pct: f32,
    pub mode: Mode,
    /// The operator's goal mark (`mark/<id>`) the robot is going to or holding: one named
    /// for it, or one for any robot the master's task split handed it (since protocol
    /// version 4). `None` when it goes elsewhere (an operator's go-to point) or does
    /// something else: the master tells a taker going to its mark from one an operator
    /// sent elsewhere by this, not by the mode alone.
    pub goal_mark: Option<u32>,
    pub role: RobotRole,
    /// The robot runs a relay router (its session is in router mode).
    pub carries_relay: bool,
    /// The global map version this node holds, if any.
    pub map: Option<MapVersion>,
    pub link_summary: Vec<LinkSummary>,
}

impl Message for Status {
    const KIND: MessageKind = MessageKind::Status;

    fn validate(&self) -> Result<(), WireError> {
        in_range("battery_pct", self.battery_pct, 0.0, 100.0)?;
        validate_links("link_summary", &self.link_summary)
    }
}
