//! SE(2) poses and the transform algebra.
//!
//! Naming follows `a_from_b`: `world_from_robot` maps points in the robot frame into the
//! world frame. Composition reads right to left: `world_from_laser = world_from_robot *
//! robot_from_laser`.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::ops::Mul;

/// Wraps an angle in radians into `(-π, π]`.
#[must_use]
pub fn normalize_angle(angle_rad: f64) -> f64 {
    let mut a = angle_rad % (2.0 * PI);
    if a <= -PI {
        a += 2.0 * PI;
    } else if a > PI {
        a -= 2.0 * PI;
    }
    a
}

/// A rigid 2D transform: translation in metres and rotation in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
}

impl Pose2 {
    pub const IDENTITY: Self = Self {
        x_m: 0.0,
        y_m: 0.0,
        theta_rad: 0.0,
    };

    /// Builds a pose; the angle is normalised into `(-π, π]`.
    #[must_use]
    pub fn new(x_m: f64, y_m: f64, theta_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            theta_rad: normalize_angle(theta_rad),
        }
    }

    /// The inverse transform: `(a_from_b).inverse() == b_from_a`.
    #[must_use]
    pub fn inverse(&self) -> Self {
        let (s, c) = self.theta_rad.sin_cos();
        Self::new(
            -(c * self.x_m + s * self.y_m),
            s * self.x_m - c * self.y_m,
            -self.theta_rad,
        )
    }

    /// Composition `self * other` (apply `other` first, then `self`).
    #[must_use]
    pub fn compose(&self, other: &Self) -> Self {
        let (s, c) = self.theta_rad.sin_cos();
        Self::new(
            self.x_m + c * other.x_m - s * other.y_m,
            self.y_m + s * other.x_m + c * other.y_m,
            self.theta_rad + other.theta_rad,
        )
    }

    /// The relative transform `self⁻¹ * other`: `other` expressed in `self`'s frame.
    /// With `a = world_from_a`, `b = world_from_b`, returns `a_from_b`.
    #[must_use]
    pub fn between(&self, other: &Self) -> Self {
        self.inverse().compose(other)
    }

    /// Maps a point given in this pose's child frame into its parent frame.
    #[must_use]
    pub fn transform_point(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let (s, c) = self.theta_rad.sin_cos();
        (self.x_m + c * x_m - s * y_m, self.y_m + s * x_m + c * y_m)
    }

    /// Euclidean length of the translation part.
    #[must_use]
    pub fn translation_norm_m(&self) -> f64 {
        self.x_m.hypot(self.y_m)
    }
}

impl Mul for Pose2 {
    type Output = Pose2;
    fn mul(self, rhs: Pose2) -> Pose2 {
        self.compose(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pose() -> impl Strategy<Value = Pose2> {
        (-100.0..100.0f64, -100.0..100.0f64, -10.0..10.0f64)
            .prop_map(|(x, y, t)| Pose2::new(x, y, t))
    }

    fn close(a: &Pose2, b: &Pose2) -> bool {
        (a.x_m - b.x_m).abs() < 1e-9
            && (a.y_m - b.y_m).abs() < 1e-9
            && normalize_angle(a.theta_rad - b.theta_rad).abs() < 1e-9
    }

    proptest! {
        #[test]
        fn inverse_cancels(p in pose()) {
            prop_assert!(close(&(p * p.inverse()), &Pose2::IDENTITY));
            prop_assert!(close(&(p.inverse() * p), &Pose2::IDENTITY));
        }

        #[test]
        fn composition_is_associative(a in pose(), b in pose(), c in pose()) {
            prop_assert!(close(&((a * b) * c), &(a * (b * c))));
        }

        #[test]
        fn between_recovers_relative(a in pose(), b in pose()) {
            prop_assert!(close(&(a * a.between(&b)), &b));
        }

        #[test]
        fn transform_point_matches_compose(p in pose(), x in -10.0..10.0f64, y in -10.0..10.0f64) {
            let q = p * Pose2::new(x, y, 0.0);
            let (tx, ty) = p.transform_point(x, y);
            prop_assert!((q.x_m - tx).abs() < 1e-9 && (q.y_m - ty).abs() < 1e-9);
        }

        #[test]
        fn normalize_is_in_range(a in -1000.0..1000.0f64) {
            let n = normalize_angle(a);
            prop_assert!(n > -PI - 1e-12 && n <= PI + 1e-12);
            prop_assert!(((a - n) / (2.0 * PI)).fract().abs() < 1e-6
                || (1.0 - ((a - n) / (2.0 * PI)).fract().abs()) < 1e-6);
        }
    }
}
