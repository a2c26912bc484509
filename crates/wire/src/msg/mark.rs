//! Map marks the operator places on the global map (goal, dock, home, danger zone); the
//! console publishes them and every robot receives them.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::ids::RobotId;
use crate::msg::pose::Frame;
use crate::validate::{finite, in_range, max_len};

/// Longest label of a mark, in bytes.
pub const MAX_MARK_LABEL_BYTES: usize = 64;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum MarkKind {
    /// Where `for_robot` (or any robot) should go.
    Goal,
    Dock,
    Home,
    /// Robots keep out of the disc.
    DangerZone,
}

/// One mark, numbered `id` by the console that placed it. A mark is replaced by a newer
/// message with the same id; `removed = true` takes it off the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapMark {
    pub id: u32,
    pub kind: MarkKind,
    pub x_m: f32,
    pub y_m: f32,
    /// Radius of the marked disc (danger zones); 0 for a point.
    pub radius_m: f32,
    /// The frame of `x_m`, `y_m`: `Global` once a global map exists.
    pub frame: Frame,
    /// A goal meant for one robot; `None` for everyone.
    pub for_robot: Option<RobotId>,
    pub label: String,
    pub removed: bool,
}

impl Message for MapMark {
    const KIND: MessageKind = MessageKind::MapMark;

    fn validate(&self) -> Result<(), WireError> {
        finite("x_m", self.x_m)?;
        finite("y_m", self.y_m)?;
        in_range("radius_m", self.radius_m, 0.0, 1000.0)?;
        max_len("label", self.label.len(), MAX_MARK_LABEL_BYTES)
    }
}
