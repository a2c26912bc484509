//! Sensor inputs to the SLAM engine, in SI units, independent of where they came from
//! (dataset replay, simulator, a robot driver) and of the wire format.

use crate::pose::Pose2;

/// One planar laser scan as the sensor produced it.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserScanInput {
    pub stamp_ns: u64,
    pub angle_min_rad: f64,
    pub angle_increment_rad: f64,
    /// Largest range the sensor reports as a real return; readings at or beyond it (and
    /// non-finite or non-positive readings) are "no return": free space up to the
    /// insertion limit, never an obstacle.
    pub range_max_m: f64,
    pub ranges_m: Vec<f32>,
    /// Mounting of the laser on the robot.
    pub robot_from_laser: Pose2,
}

/// Wheel odometry: the robot's pose in the drifting odometry frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryInput {
    pub stamp_ns: u64,
    pub odom_from_robot: Pose2,
}

/// Gyro yaw rate about the robot's z axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroInput {
    pub stamp_ns: u64,
    pub yaw_rate_radps: f64,
}

/// A ring of sonar range readings, each with its mounting on the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct SonarInput {
    pub stamp_ns: u64,
    /// `(robot_from_sonar, range_m)`; a non-finite range means no echo.
    pub readings: Vec<(Pose2, f32)>,
    pub range_max_m: f64,
    /// Full opening angle of each transducer's cone.
    pub beam_width_rad: f64,
}
