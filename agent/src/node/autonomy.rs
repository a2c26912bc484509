//! What the robot does on its own when the mission mode lets it drive (exploring, going
//! to a point, returning home). Exploration on the robot's local map and the master's
//! frontier assignment plug in here.
//!
//! Today: no planner is wired yet, so the robot stands still in autonomous modes (and
//! says so once). This is a gap, not a behaviour: see issue 5.

use meshslam_wire::Command;

use super::mapping::Mapping;
use crate::drive::Motion;

/// See the module docs.
#[derive(Debug, Default)]
pub struct Autonomy {
    warned: bool,
}

impl Autonomy {
    /// A command was applied (mission commands change the goal).
    pub fn on_command(&mut self, _command: &Command) {}

    /// The wheel command for autonomous driving at `now_ns`.
    pub fn motion(&mut self, _now_ns: u64, _mapping: &Mapping) -> Motion {
        if !self.warned {
            tracing::warn!("no exploration planner is wired into the agent yet: standing still");
            self.warned = true;
        }
        Motion::Stop
    }
}
