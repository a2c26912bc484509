//! The agent's motion authority: mission mode, teleop with a deadman, and a latching
//! e-stop. Pure: every decision takes the current time as a parameter.

use meshslam_wire::{Command, MissionCommand, Mode};
use tracing::warn;

use crate::drive::Motion;

/// Limits applied to teleop commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopLimits {
    pub max_speed_mps: f64,
    pub max_turn_radps: f64,
    /// A teleop command is obeyed at most this long after it arrived, whatever its expiry
    /// says (a console with a skewed clock cannot make the robot drive on forever).
    pub max_horizon_ns: u64,
}

/// Why a command was not obeyed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// The e-stop is latched; only `ClearEStop` is accepted.
    EStopped,
    /// The teleop command had already expired when it arrived.
    Expired,
    /// The drive cannot be steered (a replay).
    NotSteerable,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Teleop {
    v_mps: f64,
    omega_radps: f64,
    until_ns: u64,
}

/// See the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandState {
    limits: TeleopLimits,
    steerable: bool,
    /// The mission-level mode (what the robot does when nobody teleoperates it).
    mission_mode: Mode,
    teleop: Option<Teleop>,
    estopped: bool,
}

impl CommandState {
    pub fn new(limits: TeleopLimits, steerable: bool, explore_at_start: bool) -> Self {
        Self {
            limits,
            steerable,
            mission_mode: if explore_at_start {
                Mode::Exploring
            } else {
                Mode::Idle
            },
            teleop: None,
            estopped: false,
        }
    }

    /// Applies `command` received at `now_ns`.
    pub fn apply(&mut self, command: &Command, now_ns: u64) -> Result<(), Rejected> {
        match *command {
            Command::Mission(MissionCommand::EStop) => {
                self.estopped = true;
                self.teleop = None;
                Ok(())
            }
            Command::Mission(MissionCommand::ClearEStop) => {
                // The robot stays still after an e-stop until told what to do.
                if self.estopped {
                    self.estopped = false;
                    self.mission_mode = Mode::Idle;
                }
                Ok(())
            }
            _ if self.estopped => Err(Rejected::EStopped),
            _ if !self.steerable => Err(Rejected::NotSteerable),
            Command::Teleop {
                v_mps,
                omega_radps,
                expires_at_ns,
            } => {
                if expires_at_ns <= now_ns {
                    return Err(Rejected::Expired);
                }
                let until_ns = expires_at_ns.min(now_ns.saturating_add(self.limits.max_horizon_ns));
                self.teleop = Some(Teleop {
                    v_mps: f64::from(v_mps)
                        .clamp(-self.limits.max_speed_mps, self.limits.max_speed_mps),
                    omega_radps: f64::from(omega_radps)
                        .clamp(-self.limits.max_turn_radps, self.limits.max_turn_radps),
                    until_ns,
                });
                // Whoever drives by hand takes over: when the stick is released (deadman
                // expiry), the robot stays paused until a mission command resumes it.
                self.mission_mode = Mode::Paused;
                Ok(())
            }
            Command::Mission(mission) => {
                self.teleop = None;
                self.mission_mode = match mission {
                    MissionCommand::Explore => Mode::Exploring,
                    MissionCommand::Pause => Mode::Paused,
                    MissionCommand::ReturnHome => {
                        warn!("return-home has no path planner yet: the robot stops");
                        Mode::ReturningHome
                    }
                    MissionCommand::GoTo { x_m, y_m } => {
                        warn!(x_m, y_m, "go-to has no path planner yet: the robot stops");
                        Mode::GoingTo
                    }
                    MissionCommand::EStop | MissionCommand::ClearEStop => self.mission_mode,
                };
                Ok(())
            }
        }
    }

    fn active_teleop(&self, now_ns: u64) -> Option<Teleop> {
        self.teleop.filter(|t| now_ns < t.until_ns)
    }

    /// What the robot does at `now_ns`.
    pub fn motion(&self, now_ns: u64) -> Motion {
        if self.estopped {
            return Motion::Stop;
        }
        if let Some(t) = self.active_teleop(now_ns) {
            return Motion::Twist {
                v_mps: t.v_mps,
                omega_radps: t.omega_radps,
            };
        }
        match self.mission_mode {
            Mode::Exploring => Motion::Autonomous,
            _ => Motion::Stop,
        }
    }

    /// The mode reported in `Status` at `now_ns`.
    pub fn mode(&self, now_ns: u64) -> Mode {
        if self.estopped {
            Mode::EStopped
        } else if self.active_teleop(now_ns).is_some() {
            Mode::Teleop
        } else {
            self.mission_mode
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: TeleopLimits = TeleopLimits {
        max_speed_mps: 1.0,
        max_turn_radps: 1.0,
        max_horizon_ns: 2_000_000_000,
    };

    fn teleop(v: f32, expires_at_ns: u64) -> Command {
        Command::Teleop {
            v_mps: v,
            omega_radps: 0.1,
            expires_at_ns,
        }
    }

    #[test]
    fn teleop_holds_only_until_expiry_then_stops() {
        let mut s = CommandState::new(LIMITS, true, true);
        assert_eq!(s.motion(0), Motion::Autonomous);
        s.apply(&teleop(0.5, 1_000), 100).unwrap();
        assert_eq!(s.mode(500), Mode::Teleop);
        assert!(matches!(s.motion(999), Motion::Twist { v_mps, .. } if (v_mps - 0.5).abs() < 1e-6));
        // Deadman: expired means stop, not resume exploring.
        assert_eq!(s.motion(1_000), Motion::Stop);
        assert_eq!(s.mode(1_000), Mode::Paused);
        s.apply(&Command::Mission(MissionCommand::Explore), 2_000)
            .unwrap();
        assert_eq!(s.motion(2_000), Motion::Autonomous);
    }

    #[test]
    fn expired_and_far_future_teleop() {
        let mut s = CommandState::new(LIMITS, true, false);
        assert_eq!(s.apply(&teleop(0.5, 10), 10), Err(Rejected::Expired));
        assert_eq!(s.motion(10), Motion::Stop);
        // Expiry far in the future is capped to the horizon; speed is clamped.
        s.apply(&teleop(5.0, u64::MAX), 0).unwrap();
        assert!(matches!(s.motion(1_999_999_999), Motion::Twist { v_mps, .. } if v_mps == 1.0));
        assert_eq!(s.motion(2_000_000_000), Motion::Stop);
    }

    #[test]
    fn estop_latches_until_cleared() {
        let mut s = CommandState::new(LIMITS, true, true);
        s.apply(&Command::Mission(MissionCommand::EStop), 0)
            .unwrap();
        assert_eq!(s.apply(&teleop(0.5, 10_000), 1), Err(Rejected::EStopped));
        assert_eq!(
            s.apply(&Command::Mission(MissionCommand::Explore), 2),
            Err(Rejected::EStopped)
        );
        assert_eq!(s.motion(3), Motion::Stop);
        assert_eq!(s.mode(3), Mode::EStopped);
        s.apply(&Command::Mission(MissionCommand::ClearEStop), 4)
            .unwrap();
        // Cleared: idle, still not moving until told.
        assert_eq!(s.mode(5), Mode::Idle);
        assert_eq!(s.motion(5), Motion::Stop);
        s.apply(&teleop(0.5, 10_000), 6).unwrap();
        assert!(matches!(s.motion(7), Motion::Twist { .. }));
    }

    #[test]
    fn estop_cancels_running_teleop() {
        let mut s = CommandState::new(LIMITS, true, true);
        s.apply(&teleop(0.5, 1_000_000), 0).unwrap();
        s.apply(&Command::Mission(MissionCommand::EStop), 10)
            .unwrap();
        assert_eq!(s.motion(11), Motion::Stop);
    }

    #[test]
    fn replay_cannot_be_steered_but_can_be_estopped() {
        let mut s = CommandState::new(LIMITS, false, true);
        assert_eq!(s.apply(&teleop(0.5, 1_000), 0), Err(Rejected::NotSteerable));
        s.apply(&Command::Mission(MissionCommand::EStop), 0)
            .unwrap();
        assert_eq!(s.mode(1), Mode::EStopped);
    }
}
