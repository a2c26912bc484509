//! Sensor drivers: where the agent's scans, odometry and gyro come from.
//!
//! - [`synthetic::SyntheticDrive`]: a seeded robot looping around a pillar in an analytic
//!   room (ray-cast 181-beam 180° laser, drifting odometry, biased gyro). Deterministic for
//!   a given seed and sequence of `step` times.
//! - [`replay::ReplayDrive`]: replays a recorded drive (CARMEN `FLASER`/`ODOM` text log).
//! - [`bus::BusDrive`]: the simulator's sensor bus (sensor frames in, wheel commands out,
//!   on a second Zenoh session that link impairment never touches).

pub mod bus;
pub mod replay;
pub mod synthetic;
pub mod world;

use meshslam_slam::sensor::{GyroInput, LaserScanInput, OdometryInput, SonarInput};
use meshslam_wire::{CameraBlob, LinkSummary};

/// What the robot is asked to do during the next step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Follow the drive's own plan (the synthetic loop; the replay's recorded path).
    Autonomous,
    /// Drive with this twist (teleop).
    Twist { v_mps: f64, omega_radps: f64 },
    /// Stand still (deadman expired, paused, e-stop).
    Stop,
}

/// Wheel odometry with the measured twist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometrySample {
    pub odometry: OdometryInput,
    pub v_mps: f64,
    pub omega_radps: f64,
}

/// A failure of a sensor driver.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    #[error("{path}: cannot read drive file: {source}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: {reason}")]
    Format {
        path: std::path::PathBuf,
        line: usize,
        reason: String,
    },
}

/// One source of sensor readings. `step` advances the robot to `now_ns`; the other
/// methods return the readings at that time.
pub trait SensorDriver: Send + std::fmt::Debug {
    /// Short name for logs and status ("synthetic", "replay").
    fn name(&self) -> &'static str;

    /// Advances to `now_ns` under `motion` (ignored by drives that cannot be steered, such
    /// as a replay). `now_ns` never decreases.
    fn step(&mut self, now_ns: u64, motion: Motion) -> Result<(), DriveError>;

    /// The latest odometry, if any has been produced.
    fn odometry(&self) -> Option<OdometrySample>;

    /// The latest gyro reading, if the robot has a gyro.
    fn gyro(&self) -> Option<GyroInput>;

    /// A scan taken at the current time, or the newest not yet returned one; `None` when
    /// there is nothing new.
    fn take_scan(&mut self) -> Result<Option<LaserScanInput>, DriveError>;

    /// A sonar ring reading not yet returned, if the robot has sonar.
    fn take_sonar(&mut self) -> Option<SonarInput> {
        None
    }

    /// Camera blobs of objects of interest not yet returned, if the robot has a camera.
    fn take_blobs(&mut self) -> Vec<CameraBlob> {
        Vec::new()
    }

    /// The robot's battery charge, 0..=100 %, if the drive measures it.
    fn battery_pct(&self) -> Option<f32> {
        None
    }

    /// A report of the mesh radio's links not yet returned, if the drive has one (the
    /// simulator's sensor bus plays the radio's driver).
    fn take_radio_links(&mut self) -> Option<Vec<LinkSummary>> {
        None
    }

    /// Whether the drive has no more data (a replay at its end).
    fn finished(&self) -> bool {
        false
    }

    /// Whether `step` obeys [`Motion`] (false for a replay).
    fn steerable(&self) -> bool;
}
