//! A planar laser range finder (180° by default): one ray cast per beam, Gaussian range
//! noise, and dropouts reported as invalid (NaN) returns. A beam that hits nothing within
//! range reports exactly `range_max_m` ("no return", as the SLAM input defines it).

use meshslam_slam::{LaserScanInput, Pose2};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::gaussian;
use crate::world::World;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaserParams {
    pub beams: usize,
    pub fov_rad: f64,
    pub range_max_m: f64,
    pub range_noise_std_m: f64,
    /// Probability that a beam returns nothing valid.
    pub dropout_probability: f64,
    pub robot_from_laser: Pose2,
}

impl Default for LaserParams {
    /// A SICK LMS200-class scanner: 181 beams over 180°, 30 m, 1 cm noise, 0.5 % dropouts.
    fn default() -> Self {
        Self {
            beams: 181,
            fov_rad: std::f64::consts::PI,
            range_max_m: 30.0,
            range_noise_std_m: 0.01,
            dropout_probability: 0.005,
            robot_from_laser: Pose2::new(0.1, 0.0, 0.0),
        }
    }
}

/// One scan from the robot at `world_from_robot`.
pub fn laser_scan(
    world: &World,
    world_from_robot: &Pose2,
    params: &LaserParams,
    stamp_ns: u64,
    rng: &mut impl Rng,
) -> LaserScanInput {
    let world_from_laser = world_from_robot.compose(&params.robot_from_laser);
    let increment = if params.beams > 1 {
        params.fov_rad / (params.beams - 1) as f64
    } else {
        0.0
    };
    let angle_min = -params.fov_rad / 2.0;
    let origin = [world_from_laser.x_m, world_from_laser.y_m];
    let max = params.range_max_m;
    let ranges_m = (0..params.beams)
        .map(|i| {
            let a = world_from_laser.theta_rad + angle_min + i as f64 * increment;
            let hit = world.cast(origin, a, max);
            // Draw both samples for every beam so the RNG stream does not depend on hits.
            let dropout = rng.random_bool(params.dropout_probability.clamp(0.0, 1.0));
            let noise = gaussian(rng, params.range_noise_std_m);
            match hit {
                _ if dropout => f32::NAN,
                None => max as f32,
                Some(h) => (h.range_m + noise).clamp(0.0, max) as f32,
            }
        })
        .collect();
    LaserScanInput {
        stamp_ns,
        angle_min_rad: angle_min,
        angle_increment_rad: increment,
        range_max_m: max,
        ranges_m,
        robot_from_laser: params.robot_from_laser,
    }
}
