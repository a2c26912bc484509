//! Simulated robots: differential-drive kinematics with collisions against the world.

mod diff_drive;

pub use diff_drive::{CollisionResponse, DiffDrive, DiffDriveParams, StepOutcome, VelocityCommand};
