//! Commands from the console (or a master) to one robot, on the robot's `cmd` key.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::validate::finite;

/// Largest speed a teleop command may ask for; anything above is a corrupt message.
pub const MAX_TELEOP_SPEED_MPS: f32 = 10.0;
/// Largest turn rate a teleop command may ask for.
pub const MAX_TELEOP_TURN_RADPS: f32 = 10.0;

/// What the robot should do on its own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MissionCommand {
    Explore,
    Pause,
    ReturnHome,
    /// Drive to a point of the global map frame.
    GoTo {
        x_m: f32,
        y_m: f32,
    },
    /// Stop now and stay stopped until `ClearEStop`.
    EStop,
    ClearEStop,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Command {
    /// Drive with this twist until `expires_at_ns`; after that the robot stops unless a
    /// newer command arrived (deadman). `expires_at_ns` is on the sender's clock, like the
    /// envelope's `stamp_ns`. On a site without GPS or NTP the clocks may disagree: a
    /// receiver that cannot trust them uses [`Command::ttl_ns`] from the moment it
    /// received the command (always capped by its own maximum horizon).
    Teleop {
        v_mps: f32,
        omega_radps: f32,
        expires_at_ns: u64,
    },
    Mission(MissionCommand),
}

impl Command {
    /// For a teleop command sent at `stamp_ns` (the envelope's stamp), how long it stays
    /// valid: `expires_at_ns - stamp_ns`, 0 if it was already expired when sent. `None`
    /// for mission commands, which do not expire.
    pub fn ttl_ns(&self, stamp_ns: u64) -> Option<u64> {
        match *self {
            Command::Teleop { expires_at_ns, .. } => Some(expires_at_ns.saturating_sub(stamp_ns)),
            Command::Mission(_) => None,
        }
    }
}

impl Message for Command {
    const KIND: MessageKind = MessageKind::Command;

    fn validate(&self) -> Result<(), WireError> {
        match *self {
            Command::Teleop {
                v_mps, omega_radps, ..
            } => {
                finite("v_mps", v_mps)?;
                finite("omega_radps", omega_radps)?;
                if v_mps.abs() > MAX_TELEOP_SPEED_MPS {
                    return Err(WireError::invalid(
                        "v_mps",
                        format!("{v_mps} m/s is too fast"),
                    ));
                }
                if omega_radps.abs() > MAX_TELEOP_TURN_RADPS {
                    return Err(WireError::invalid(
                        "omega_radps",
                        format!("{omega_radps} rad/s is too fast"),
                    ));
                }
                Ok(())
            }
            Command::Mission(MissionCommand::GoTo { x_m, y_m }) => {
                finite("x_m", x_m)?;
                finite("y_m", y_m)
            }
            Command::Mission(_) => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ttl_and_limits() {
        let t = Command::Teleop {
            v_mps: 0.5,
            omega_radps: 0.0,
            expires_at_ns: 1_500,
        };
        assert_eq!(t.ttl_ns(1_000), Some(500));
        assert_eq!(t.ttl_ns(2_000), Some(0));
        assert_eq!(Command::Mission(MissionCommand::EStop).ttl_ns(0), None);
        t.validate().unwrap();
        let fast = Command::Teleop {
            v_mps: 11.0,
            omega_radps: 0.0,
            expires_at_ns: 0,
        };
        assert!(fast.validate().is_err());
        let nan = Command::Mission(MissionCommand::GoTo {
            x_m: f32::NAN,
            y_m: 0.0,
        });
        assert!(nan.validate().is_err());
    }
}
