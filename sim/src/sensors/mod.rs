//! Simulated sensors. Each reads the ground truth (a [`crate::robot::Scene`]: the grid and
//! the other robots' bodies; and the robot's pose), adds noise drawn
//! from an injected seeded RNG, and produces the SLAM crate's input types stamped with the
//! `stamp_ns` it is given (the camera produces [`CameraDetection`]s).

mod camera;
mod gyro;
mod laser;
mod odometry;
mod sonar;

pub use camera::{CameraDetection, CameraParams, camera_detections};
pub use gyro::{Gyro, GyroParams};
pub use laser::{LaserParams, laser_scan};
pub use odometry::{Odometry, OdometryParams};
pub use sonar::{SonarParams, sonar_ring};

/// A zero-mean Gaussian sample with standard deviation `std` (0 when `std` is not > 0).
pub(crate) fn gaussian(rng: &mut impl rand::Rng, std: f64) -> f64 {
    if std > 0.0 && std.is_finite() {
        let z: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng);
        z * std
    } else {
        0.0
    }
}
