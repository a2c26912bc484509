//! The agent's motion authority: mission mode, teleop with a deadman, and a latching
//! e-stop. Pure: every decision takes the current time as a parameter.
//!
//! The teleop deadman never compares the sender's clock with ours (robots' clocks are not
//! synchronised on a site without GPS or NTP): a teleop command is obeyed for its relative
//! lifetime [`Command::ttl_ns`] (`expires_at_ns - stamp_ns`, both on the sender's clock),
//! counted from the moment it arrived here on our clock, capped by `max_horizon_ns`.

use meshslam_wire::{Command, MissionCommand, Mode};

use crate::drive::Motion;

/// Limits applied to teleop commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopLimits {
    pub max_speed_mps: f64,
    pub max_turn_radps: f64,
    /// A teleop command is obeyed at most this long after it arrived, whatever its
    /// lifetime says (a faulty console cannot make the robot drive on forever).
    pub max_horizon_ns: u64,
}

/// Why a command was not obeyed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// The e-stop is latched; only `ClearEStop` is accepted.
    EStopped,
    /// The teleop command had no lifetime left (its expiry was not after its stamp).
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

    /// Applies `command`, stamped `stamp_ns` by its sender (sender's clock), received at
    /// `now_ns` (our clock).
    pub fn apply(&mut self, command: &Command, stamp_ns: u64, now_ns: u64) -> Result<(), Rejected> {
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
                v_mps, omega_radps, ..
            } => {
                let ttl_ns = command.ttl_ns(stamp_ns).unwrap_or(0);
                if ttl_ns == 0 {
                    return Err(Rejected::Expired);
                }
                let until_ns = now_ns.saturating_add(ttl_ns.min(self.limits.max_horizon_ns));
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
                    // The node's autonomy plans the way (docs/exploration.md).
                    MissionCommand::ReturnHome => Mode::ReturningHome,
                    MissionCommand::GoTo { .. } => Mode::GoingTo,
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
            // The node's autonomy drives: exploring, or planning its way home or to the
            // operator's point (it stops there by itself).
            Mode::Exploring | Mode::ReturningHome | Mode::GoingTo => Motion::Autonomous,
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

    /// A teleop command stamped `stamp_ns` that stays valid for `ttl_ns`.
    fn teleop(v: f32, stamp_ns: u64, ttl_ns: u64) -> (Command, u64) {
        (
            Command::Teleop {
                v_mps: v,
                omega_radps: 0.1,
                expires_at_ns: stamp_ns + ttl_ns,
            },
            stamp_ns,
        )
    }

    fn apply(
        s: &mut CommandState,
        (c, stamp_ns): (Command, u64),
        now_ns: u64,
    ) -> Result<(), Rejected> {
        s.apply(&c, stamp_ns, now_ns)
    }

    fn mission(c: MissionCommand) -> (Command, u64) {
        (Command::Mission(c), 0)
    }

    #[test]
    fn teleop_holds_only_for_its_lifetime_then_stops() {
        let mut s = CommandState::new(LIMITS, true, true);
        assert_eq!(s.motion(0), Motion::Autonomous);
        // Sent at 50 on the sender's clock, valid 900 ns, received at 100 on ours.
        apply(&mut s, teleop(0.5, 50, 900), 100).unwrap();
        assert_eq!(s.mode(500), Mode::Teleop);
        assert!(matches!(s.motion(999), Motion::Twist { v_mps, .. } if (v_mps - 0.5).abs() < 1e-6));
        // Deadman: 900 ns after arrival means stop, not resume exploring.
        assert_eq!(s.motion(1_000), Motion::Stop);
        assert_eq!(s.mode(1_000), Mode::Paused);
        apply(&mut s, mission(MissionCommand::Explore), 2_000).unwrap();
        assert_eq!(s.motion(2_000), Motion::Autonomous);
    }

    #[test]
    fn lifetime_is_independent_of_the_senders_clock() {
        // The console's clock is an hour ahead of ours, then an hour behind: the robot
        // drives for the command's lifetime either way, counted from arrival.
        let hour_ns = 3_600_000_000_000;
        let now_ns = 2 * hour_ns;
        for stamp_ns in [now_ns + hour_ns, now_ns - hour_ns] {
            let mut s = CommandState::new(LIMITS, true, false);
            apply(&mut s, teleop(0.5, stamp_ns, 500_000_000), now_ns).unwrap();
            assert!(matches!(
                s.motion(now_ns + 499_999_999),
                Motion::Twist { .. }
            ));
            assert_eq!(s.motion(now_ns + 500_000_000), Motion::Stop);
        }
    }

    #[test]
    fn expired_and_overlong_teleop() {
        let mut s = CommandState::new(LIMITS, true, false);
        // No lifetime left when sent (expiry at or before its own stamp).
        assert_eq!(
            apply(&mut s, teleop(0.5, 10, 0), 10),
            Err(Rejected::Expired)
        );
        let backwards = Command::Teleop {
            v_mps: 0.5,
            omega_radps: 0.0,
            expires_at_ns: 5,
        };
        assert_eq!(s.apply(&backwards, 10, 0), Err(Rejected::Expired));
        assert_eq!(s.motion(10), Motion::Stop);
        // A lifetime far beyond the horizon is capped to it; speed is clamped.
        let forever = Command::Teleop {
            v_mps: 5.0,
            omega_radps: 0.0,
            expires_at_ns: u64::MAX,
        };
        s.apply(&forever, 0, 0).unwrap();
        assert!(matches!(s.motion(1_999_999_999), Motion::Twist { v_mps, .. } if v_mps == 1.0));
        assert_eq!(s.motion(2_000_000_000), Motion::Stop);
    }

    #[test]
    fn estop_latches_until_cleared() {
        let mut s = CommandState::new(LIMITS, true, true);
        apply(&mut s, mission(MissionCommand::EStop), 0).unwrap();
        assert_eq!(
            apply(&mut s, teleop(0.5, 1, 10_000), 1),
            Err(Rejected::EStopped)
        );
        assert_eq!(
            apply(&mut s, mission(MissionCommand::Explore), 2),
            Err(Rejected::EStopped)
        );
        assert_eq!(s.motion(3), Motion::Stop);
        assert_eq!(s.mode(3), Mode::EStopped);
        apply(&mut s, mission(MissionCommand::ClearEStop), 4).unwrap();
        // Cleared: idle, still not moving until told.
        assert_eq!(s.mode(5), Mode::Idle);
        assert_eq!(s.motion(5), Motion::Stop);
        apply(&mut s, teleop(0.5, 6, 10_000), 6).unwrap();
        assert!(matches!(s.motion(7), Motion::Twist { .. }));
    }

    #[test]
    fn estop_cancels_running_teleop() {
        let mut s = CommandState::new(LIMITS, true, true);
        apply(&mut s, teleop(0.5, 0, 1_000_000), 0).unwrap();
        apply(&mut s, mission(MissionCommand::EStop), 10).unwrap();
        assert_eq!(s.motion(11), Motion::Stop);
    }

    #[test]
    fn replay_cannot_be_steered_but_can_be_estopped() {
        let mut s = CommandState::new(LIMITS, false, true);
        assert_eq!(
            apply(&mut s, teleop(0.5, 0, 1_000), 0),
            Err(Rejected::NotSteerable)
        );
        apply(&mut s, mission(MissionCommand::EStop), 0).unwrap();
        assert_eq!(s.mode(1), Mode::EStopped);
    }
}
