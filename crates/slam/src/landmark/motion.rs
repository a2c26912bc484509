//! Velocity motion model, accumulated once for all particles.
//!
//! A velocity input `(v, ω)` holds until the next one. Each integration step of length `dt`
//! moves the robot by `Δs = v dt` along an arc turning by `Δθ = ω dt` (midpoint form) with
//! zero-mean noise on forward displacement, sideways slip and heading whose variances grow
//! linearly with |Δs| and |Δθ| (see [`MotionNoise`]).
//!
//! Since every particle receives the same inputs, the relative motion since the last time
//! the particles were sampled, and its first-order covariance, are the same for all of them
//! when expressed in the frame of each particle's pose at that time. [`MotionIncrement`]
//! holds that mean and covariance; a particle at pose `p` predicts `p ⊕ Δ` with covariance
//! `R(θ_p) P R(θ_p)ᵀ`.

use crate::pose::Pose2;
use nalgebra::{Matrix3, Vector3};

use super::options::MotionNoise;

/// Commanded or measured body velocities, valid from `stamp_ns` until the next input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityInput {
    pub stamp_ns: u64,
    pub v_mps: f64,
    pub omega_radps: f64,
}

/// Mean relative motion and its covariance since the last sampling instant.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionIncrement {
    /// `previous_from_current` mean.
    pub mean: Pose2,
    /// Covariance of (x, y, θ) of `mean`, in the previous pose's frame.
    pub covariance: Matrix3<f64>,
    /// Total |Δs| and |Δθ| accumulated (path length, not displacement).
    pub travelled_m: f64,
    pub turned_rad: f64,
}

impl Default for MotionIncrement {
    fn default() -> Self {
        Self {
            mean: Pose2::IDENTITY,
            covariance: Matrix3::zeros(),
            travelled_m: 0.0,
            turned_rad: 0.0,
        }
    }
}

/// The local motion of one step: midpoint arc.
#[must_use]
pub fn step_pose(ds_m: f64, dtheta_rad: f64) -> Pose2 {
    let half = 0.5 * dtheta_rad;
    Pose2::new(ds_m * half.cos(), ds_m * half.sin(), dtheta_rad)
}

impl MotionIncrement {
    /// Appends one step of forward displacement `ds_m` and rotation `dtheta_rad`.
    pub fn push_step(&mut self, ds_m: f64, dtheta_rad: f64, noise: &MotionNoise) {
        let step = step_pose(ds_m, dtheta_rad);
        let (s, c) = self.mean.theta_rad.sin_cos();
        // d(mean ⊕ step)/d(mean)
        let g = Matrix3::new(
            1.0,
            0.0,
            -s * step.x_m - c * step.y_m,
            0.0,
            1.0,
            c * step.x_m - s * step.y_m,
            0.0,
            0.0,
            1.0,
        );
        // d(mean ⊕ step)/d(forward, lateral, heading) noise, evaluated at the mean step.
        let (sh, ch) = (0.5 * dtheta_rad).sin_cos();
        let d_step = Matrix3::new(
            ch,
            -sh,
            -0.5 * ds_m * sh,
            sh,
            ch,
            0.5 * ds_m * ch,
            0.0,
            0.0,
            1.0,
        );
        let rot = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let v = rot * d_step;
        let (abs_s, abs_t) = (ds_m.abs(), dtheta_rad.abs());
        let m = Matrix3::from_diagonal(&Vector3::new(
            noise.forward_var_per_m * abs_s + noise.forward_var_per_rad * abs_t,
            noise.lateral_var_per_m * abs_s,
            noise.heading_var_per_m * abs_s + noise.heading_var_per_rad * abs_t,
        ));
        let p = g * self.covariance * g.transpose() + v * m * v.transpose();
        self.covariance = (p + p.transpose()) * 0.5;
        self.mean = self.mean * step;
        self.travelled_m += abs_s;
        self.turned_rad += abs_t;
    }

    /// Predicted mean and covariance (world frame) for a particle at `pose`.
    #[must_use]
    pub fn predict_from(&self, pose: &Pose2) -> (Vector3<f64>, Matrix3<f64>) {
        let mean = *pose * self.mean;
        let (s, c) = pose.theta_rad.sin_cos();
        let rot = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let cov = rot * self.covariance * rot.transpose();
        (
            Vector3::new(mean.x_m, mean.y_m, mean.theta_rad),
            (cov + cov.transpose()) * 0.5,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_motion_integrates_exactly() {
        let mut inc = MotionIncrement::default();
        for _ in 0..100 {
            inc.push_step(0.01, 0.0, &MotionNoise::default());
        }
        assert!((inc.mean.x_m - 1.0).abs() < 1e-12 && inc.mean.y_m.abs() < 1e-12);
        // Forward variance is linear in distance: 0.01 m²/m · 1 m.
        assert!((inc.covariance[(0, 0)] - 0.01).abs() < 1e-12);
    }

    #[test]
    fn circle_closes_and_noise_is_rate_independent() {
        let noise = MotionNoise::default();
        let run = |steps: usize| {
            let mut inc = MotionIncrement::default();
            let dt = 10.0 / steps as f64;
            let (v, w) = (0.2 * std::f64::consts::PI, 0.2 * std::f64::consts::PI);
            for _ in 0..steps {
                inc.push_step(v * dt, w * dt, &noise);
            }
            inc
        };
        let coarse = run(200);
        let fine = run(2000);
        // One full circle of radius 1 m: back to the start.
        assert!(fine.mean.translation_norm_m() < 1e-3, "{:?}", fine.mean);
        for i in 0..3 {
            for j in 0..3 {
                let (a, b) = (coarse.covariance[(i, j)], fine.covariance[(i, j)]);
                assert!(
                    (a - b).abs() < 0.02 * b.abs().max(1e-4),
                    "({i},{j}) {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn prediction_rotates_covariance_into_the_particle_frame() {
        let mut inc = MotionIncrement::default();
        inc.push_step(
            1.0,
            0.0,
            &MotionNoise {
                lateral_var_per_m: 0.0,
                heading_var_per_m: 0.0,
                ..MotionNoise::default()
            },
        );
        let (mean, cov) = inc.predict_from(&Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2));
        assert!((mean.x - 1.0).abs() < 1e-12 && (mean.y - 2.0).abs() < 1e-12);
        // Forward uncertainty now lies along world y.
        assert!(cov[(0, 0)].abs() < 1e-12 && (cov[(1, 1)] - 0.01).abs() < 1e-12);
    }
}
