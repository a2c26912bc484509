//! Wheel odometry with drift: each true motion increment is decomposed into rotation,
//! translation, rotation and perturbed with the four noise terms of the odometry motion
//! model (Thrun, Burgard & Fox, *Probabilistic Robotics*, table 5.6): the variance of the
//! rotations is `a1 rot² + a2 trans²`, of the translation `a3 trans² + a4 (rot1² + rot2²)`.
//! The noisy increments accumulate in the odometry frame, which starts at the identity.

use meshslam_slam::{OdometryInput, Pose2, normalize_angle};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::gaussian;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryParams {
    /// rad² of rotation noise per rad² of rotation.
    pub a1_rot_from_rot: f64,
    /// rad² of rotation noise per m² of translation.
    pub a2_rot_from_trans: f64,
    /// m² of translation noise per m² of translation.
    pub a3_trans_from_trans: f64,
    /// m² of translation noise per rad² of rotation.
    pub a4_trans_from_rot: f64,
}

impl Default for OdometryParams {
    /// Indoor wheels: about 2 % translation and 2° per metre heading drift (1σ).
    fn default() -> Self {
        Self {
            a1_rot_from_rot: 0.01,
            a2_rot_from_trans: 0.0006,
            a3_trans_from_trans: 0.0004,
            a4_trans_from_rot: 0.0001,
        }
    }
}

/// Odometry of one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    params: OdometryParams,
    last_true: Pose2,
    odom_from_robot: Pose2,
}

impl Odometry {
    /// Starts at the robot's true pose; the odometry frame starts at the identity.
    #[must_use]
    pub fn new(params: OdometryParams, world_from_robot: Pose2) -> Self {
        Self {
            params,
            last_true: world_from_robot,
            odom_from_robot: Pose2::IDENTITY,
        }
    }

    /// The odometry reading after the robot moved to `world_from_robot`.
    pub fn read(
        &mut self,
        world_from_robot: &Pose2,
        stamp_ns: u64,
        rng: &mut impl Rng,
    ) -> OdometryInput {
        let delta = self.last_true.between(world_from_robot);
        self.last_true = *world_from_robot;
        let mut trans = delta.x_m.hypot(delta.y_m);
        let mut rot1 = if trans < 1e-9 {
            0.0
        } else {
            delta.y_m.atan2(delta.x_m)
        };
        // Driving backwards is a small rotation and a negative translation, not a half turn.
        if rot1.abs() > std::f64::consts::FRAC_PI_2 {
            rot1 = normalize_angle(rot1 + std::f64::consts::PI);
            trans = -trans;
        }
        let rot2 = normalize_angle(delta.theta_rad - rot1);
        let p = &self.params;
        let std = |v: f64| v.max(0.0).sqrt();
        let t2 = trans * trans;
        let rot1_n = rot1
            + gaussian(
                rng,
                std(p.a1_rot_from_rot * rot1 * rot1 + p.a2_rot_from_trans * t2),
            );
        let trans_n = trans
            + gaussian(
                rng,
                std(p.a3_trans_from_trans * t2 + p.a4_trans_from_rot * (rot1 * rot1 + rot2 * rot2)),
            );
        let rot2_n = rot2
            + gaussian(
                rng,
                std(p.a1_rot_from_rot * rot2 * rot2 + p.a2_rot_from_trans * t2),
            );
        let noisy = Pose2::new(
            trans_n * rot1_n.cos(),
            trans_n * rot1_n.sin(),
            rot1_n + rot2_n,
        );
        self.odom_from_robot = self.odom_from_robot.compose(&noisy);
        OdometryInput {
            stamp_ns,
            odom_from_robot: self.odom_from_robot,
        }
    }
}
