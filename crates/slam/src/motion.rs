//! Motion: odometry interpolation at scan stamps, gyro heading integration, and the
//! odometry motion model with the four noise terms α1..α4 (Thrun, Burgard & Fox,
//! "Probabilistic Robotics", table 5.6: rotation-translation-rotation decomposition).

use crate::pose::{Pose2, normalize_angle};
use crate::sensor::{GyroInput, OdometryInput};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Noise of the odometry motion model (variances per squared motion) and gyro fusion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionModelOptions {
    /// Rotation noise from rotation (rad²/rad²).
    pub alpha1: f64,
    /// Rotation noise from translation (rad²/m²).
    pub alpha2: f64,
    /// Translation noise from translation (m²/m²).
    pub alpha3: f64,
    /// Translation noise from rotation (m²/rad²).
    pub alpha4: f64,
    /// Noise floor on each axis so a standing robot still gets some spread (m, rad).
    pub min_translation_sigma_m: f64,
    pub min_rotation_sigma_rad: f64,
    /// Share of the heading increment taken from the gyro when gyro data covers the
    /// interval (1 = gyro replaces odometry heading, 0 = gyro ignored).
    pub gyro_weight: f64,
}

impl Default for MotionModelOptions {
    fn default() -> Self {
        Self {
            alpha1: 0.05,
            alpha2: 0.05,
            alpha3: 0.05,
            alpha4: 0.01,
            min_translation_sigma_m: 0.005,
            min_rotation_sigma_rad: 0.005,
            gyro_weight: 1.0,
        }
    }
}

/// The three-part decomposition of a motion increment, driving backwards handled by a
/// negative translation.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Decomposed {
    rot1: f64,
    trans: f64,
    rot2: f64,
}

fn decompose(delta: &Pose2) -> Decomposed {
    let trans = delta.translation_norm_m();
    if trans < 1e-4 {
        return Decomposed {
            rot1: 0.0,
            trans: 0.0,
            rot2: delta.theta_rad,
        };
    }
    let mut rot1 = delta.y_m.atan2(delta.x_m);
    let mut t = trans;
    if rot1.abs() > std::f64::consts::FRAC_PI_2 {
        rot1 = normalize_angle(rot1 + std::f64::consts::PI);
        t = -trans;
    }
    Decomposed {
        rot1,
        trans: t,
        rot2: normalize_angle(delta.theta_rad - rot1),
    }
}

impl MotionModelOptions {
    /// Draws a noisy version of the odometry increment `delta` (robot frame).
    pub fn sample(&self, delta: &Pose2, rng: &mut impl Rng) -> Pose2 {
        let d = decompose(delta);
        let t2 = d.trans * d.trans;
        let n = |rng: &mut dyn rand::RngCore| -> f64 { StandardNormal.sample(rng) };
        let s_rot1 =
            (self.alpha1 * d.rot1 * d.rot1 + self.alpha2 * t2).sqrt() + self.min_rotation_sigma_rad;
        let s_trans = (self.alpha3 * t2 + self.alpha4 * (d.rot1 * d.rot1 + d.rot2 * d.rot2)).sqrt()
            + self.min_translation_sigma_m;
        let s_rot2 =
            (self.alpha1 * d.rot2 * d.rot2 + self.alpha2 * t2).sqrt() + self.min_rotation_sigma_rad;
        let rot1 = d.rot1 + s_rot1 * n(rng);
        let trans = d.trans + s_trans * n(rng);
        let rot2 = d.rot2 + s_rot2 * n(rng);
        Pose2::new(trans * rot1.cos(), trans * rot1.sin(), rot1 + rot2)
    }

    /// Standard deviations (translation m, rotation rad) of the increment `delta`, for
    /// weighting a pose against the odometry prediction.
    #[must_use]
    pub fn sigmas(&self, delta: &Pose2) -> (f64, f64) {
        let t = delta.translation_norm_m();
        let r = delta.theta_rad.abs();
        (
            (self.alpha3 * t * t + self.alpha4 * r * r).sqrt() + self.min_translation_sigma_m,
            (self.alpha1 * r * r + self.alpha2 * t * t).sqrt() + self.min_rotation_sigma_rad,
        )
    }

    /// Gaussian log-density (up to a constant) of `pose` given the prediction
    /// `predicted = previous ∘ delta`.
    #[must_use]
    pub fn log_density(&self, delta: &Pose2, predicted: &Pose2, pose: &Pose2) -> f64 {
        let (st, sr) = self.sigmas(delta);
        let e = predicted.between(pose);
        -0.5 * ((e.x_m * e.x_m + e.y_m * e.y_m) / (st * st) + e.theta_rad * e.theta_rad / (sr * sr))
    }
}

/// Recent odometry, interpolated at scan stamps. Bounded: the oldest samples are dropped.
#[derive(Debug, Clone)]
pub struct OdometryBuffer {
    samples: VecDeque<OdometryInput>,
    capacity: usize,
}

impl OdometryBuffer {
    #[must_use]
    pub fn new(capacity: usize) -> Self {
        Self {
            samples: VecDeque::with_capacity(capacity.min(4096)),
            capacity: capacity.max(2),
        }
    }

    /// Adds a sample; samples older than the newest are ignored (input is in stamp order).
    pub fn push(&mut self, odom: &OdometryInput) {
        if let Some(last) = self.samples.back()
            && odom.stamp_ns < last.stamp_ns
        {
            return;
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(*odom);
    }

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The newest sample's pose.
    #[must_use]
    pub fn latest(&self) -> Option<Pose2> {
        self.samples.back().map(|s| s.odom_from_robot)
    }

    /// `odom_from_robot` at `stamp_ns`: linear interpolation between the bracketing samples,
    /// the nearest sample outside the buffered span; None without samples.
    #[must_use]
    pub fn at(&self, stamp_ns: u64) -> Option<Pose2> {
        let first = self.samples.front()?;
        if stamp_ns <= first.stamp_ns {
            return Some(first.odom_from_robot);
        }
        let i = self.samples.partition_point(|s| s.stamp_ns <= stamp_ns);
        if i >= self.samples.len() {
            return self.samples.back().map(|s| s.odom_from_robot);
        }
        let (a, b) = (&self.samples[i - 1], &self.samples[i]);
        let span = (b.stamp_ns - a.stamp_ns) as f64;
        let t = if span > 0.0 {
            (stamp_ns - a.stamp_ns) as f64 / span
        } else {
            1.0
        };
        let (pa, pb) = (a.odom_from_robot, b.odom_from_robot);
        Some(Pose2::new(
            pa.x_m + t * (pb.x_m - pa.x_m),
            pa.y_m + t * (pb.y_m - pa.y_m),
            pa.theta_rad + t * normalize_angle(pb.theta_rad - pa.theta_rad),
        ))
    }
}

/// Integrates gyro yaw rate (trapezoid rule) since the last [`GyroIntegrator::take`].
#[derive(Debug, Clone, Default)]
pub struct GyroIntegrator {
    last: Option<GyroInput>,
    yaw_rad: f64,
    covered_ns: u64,
}

impl GyroIntegrator {
    pub fn push(&mut self, gyro: &GyroInput) {
        if let Some(last) = self.last {
            if gyro.stamp_ns <= last.stamp_ns {
                return;
            }
            let dt_ns = gyro.stamp_ns - last.stamp_ns;
            self.yaw_rad += 0.5 * (last.yaw_rate_radps + gyro.yaw_rate_radps) * dt_ns as f64 * 1e-9;
            self.covered_ns += dt_ns;
        }
        self.last = Some(*gyro);
    }

    /// The heading change integrated since the previous call, if gyro data covered at least
    /// half of `interval_ns`; resets the accumulator.
    pub fn take(&mut self, interval_ns: u64) -> Option<f64> {
        let out = (self.covered_ns > 0 && self.covered_ns.saturating_mul(2) >= interval_ns)
            .then_some(self.yaw_rad);
        self.yaw_rad = 0.0;
        self.covered_ns = 0;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn interpolates_odometry() {
        let mut b = OdometryBuffer::new(10);
        b.push(&OdometryInput {
            stamp_ns: 100,
            odom_from_robot: Pose2::new(0.0, 0.0, 3.0),
        });
        b.push(&OdometryInput {
            stamp_ns: 200,
            odom_from_robot: Pose2::new(1.0, 2.0, -3.0),
        });
        let p = b.at(150).unwrap_or_default();
        assert!((p.x_m - 0.5).abs() < 1e-12 && (p.y_m - 1.0).abs() < 1e-12);
        // Interpolation takes the short way across ±π.
        assert!((normalize_angle(p.theta_rad - std::f64::consts::PI)).abs() < 1e-9);
        assert_eq!(b.at(50).map(|p| p.x_m), Some(0.0));
        assert_eq!(b.at(500).map(|p| p.x_m), Some(1.0));
    }

    #[test]
    fn sampling_is_centred_and_scaled() {
        let m = MotionModelOptions::default();
        let delta = Pose2::new(0.5, 0.0, 0.2);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let (mut sx, mut sy, mut st, mut sxx) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let s = m.sample(&delta, &mut rng);
            sx += s.x_m;
            sy += s.y_m;
            st += s.theta_rad;
            sxx += (s.x_m - 0.5) * (s.x_m - 0.5);
        }
        let nf = f64::from(n);
        assert!(
            (sx / nf - 0.5).abs() < 0.01 && (sy / nf).abs() < 0.02 && (st / nf - 0.2).abs() < 0.01
        );
        let sd = (sxx / nf).sqrt();
        let (st_expected, _) = m.sigmas(&delta);
        assert!(
            sd > 0.5 * st_expected && sd < 2.0 * st_expected,
            "{sd} vs {st_expected}"
        );
    }

    #[test]
    fn backwards_motion_stays_backwards() {
        let m = MotionModelOptions {
            alpha1: 0.0,
            alpha2: 0.0,
            alpha3: 0.0,
            alpha4: 0.0,
            min_translation_sigma_m: 0.0,
            min_rotation_sigma_rad: 0.0,
            gyro_weight: 1.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let s = m.sample(&Pose2::new(-0.3, 0.01, 0.05), &mut rng);
        assert!(
            (s.x_m + 0.3).abs() < 1e-9
                && (s.y_m - 0.01).abs() < 1e-9
                && (s.theta_rad - 0.05).abs() < 1e-9
        );
    }

    #[test]
    fn gyro_integrates() {
        let mut g = GyroIntegrator::default();
        for i in 0..=10u64 {
            g.push(&GyroInput {
                stamp_ns: i * 100_000_000,
                yaw_rate_radps: 0.5,
            });
        }
        let yaw = g.take(1_000_000_000).unwrap_or(f64::NAN);
        assert!((yaw - 0.5).abs() < 1e-9);
        assert_eq!(g.take(1_000_000_000), None);
    }
}
