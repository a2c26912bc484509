//! Simulated robots: differential-drive kinematics with collisions against the world and
//! each other ([`Scene`]: the grid plus the other robots' discs).

mod diff_drive;
mod scene;

pub use diff_drive::{
    CollisionResponse, DiffDrive, DiffDriveParams, StepOutcome, VelocityCommand, step_robots,
};
pub use scene::{Blocked, Disc, Scene};
