//! Range-bearing measurement model `z = h(x, m)` with its Jacobians and inverse.

use crate::pose::normalize_angle;
use nalgebra::{Matrix2, Matrix2x3, Vector2, Vector3};

use super::options::MeasurementNoise;

/// One observation of a landmark with known identity, in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeBearing {
    /// Known data association (e.g. the MR.CLAM subject number).
    pub landmark_id: u32,
    pub range_m: f64,
    /// Counter-clockwise from the robot's x axis.
    pub bearing_rad: f64,
}

impl RangeBearing {
    #[must_use]
    pub fn as_vector(&self) -> Vector2<f64> {
        Vector2::new(self.range_m, self.bearing_rad)
    }
}

/// Predicted observation of landmark `m` from pose `x` = (x, y, θ), with the Jacobians with
/// respect to the pose (`h_pose`, 2x3) and to the landmark (`h_landmark`, 2x2).
#[derive(Debug, Clone, Copy)]
pub struct Prediction {
    pub z: Vector2<f64>,
    pub h_pose: Matrix2x3<f64>,
    pub h_landmark: Matrix2<f64>,
}

/// `None` when the landmark coincides with the robot (the model is singular there).
#[must_use]
pub fn predict(pose: &Vector3<f64>, landmark: &Vector2<f64>) -> Option<Prediction> {
    let dx = landmark.x - pose.x;
    let dy = landmark.y - pose.y;
    let q = dx * dx + dy * dy;
    if q < 1e-12 {
        return None;
    }
    let r = q.sqrt();
    let z = Vector2::new(r, normalize_angle(dy.atan2(dx) - pose.z));
    let h_landmark = Matrix2::new(dx / r, dy / r, -dy / q, dx / q);
    let h_pose = Matrix2x3::new(-dx / r, -dy / r, 0.0, dy / q, -dx / q, -1.0);
    Some(Prediction {
        z,
        h_pose,
        h_landmark,
    })
}

/// Innovation `z - ẑ` with the bearing wrapped.
#[must_use]
pub fn innovation(z: &Vector2<f64>, predicted: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(z.x - predicted.x, normalize_angle(z.y - predicted.y))
}

/// Inverse model: the landmark position seen at `z` from `pose`.
#[must_use]
pub fn landmark_from(pose: &Vector3<f64>, z: &RangeBearing) -> Vector2<f64> {
    let angle = pose.z + z.bearing_rad;
    Vector2::new(
        pose.x + z.range_m * angle.cos(),
        pose.y + z.range_m * angle.sin(),
    )
}

/// Measurement covariance Q for an observation at `range_m`.
#[must_use]
pub fn noise_covariance(noise: &MeasurementNoise, range_m: f64) -> Matrix2<f64> {
    let sigma_r = noise.range_sigma_m + noise.range_sigma_fraction * range_m.abs();
    Matrix2::new(
        sigma_r * sigma_r,
        0.0,
        0.0,
        noise.bearing_sigma_rad * noise.bearing_sigma_rad,
    )
}

/// `-½ d² - ½ ln|2πS|` with `d²` capped at `gate_sq`; returns (log-likelihood, d², S⁻¹).
/// `None` if S is not positive definite.
#[must_use]
pub fn gated_log_likelihood(
    nu: &Vector2<f64>,
    s: &Matrix2<f64>,
    gate_sq: f64,
) -> Option<(f64, f64, Matrix2<f64>)> {
    let det = s.determinant();
    if !(det > 0.0 && det.is_finite()) {
        return None;
    }
    let s_inv = s.try_inverse()?;
    let d_sq = (nu.transpose() * s_inv * nu).x;
    let log_norm = -0.5 * ((2.0 * std::f64::consts::PI).powi(2) * det).ln();
    Some((log_norm - 0.5 * d_sq.min(gate_sq), d_sq, s_inv))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prediction_and_inverse_agree() {
        let pose = Vector3::new(1.0, -2.0, 0.7);
        let z = RangeBearing {
            landmark_id: 1,
            range_m: 3.0,
            bearing_rad: -0.4,
        };
        let m = landmark_from(&pose, &z);
        let p = predict(&pose, &m).unwrap();
        assert!((p.z.x - 3.0).abs() < 1e-12 && (p.z.y + 0.4).abs() < 1e-12);
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let pose = Vector3::new(0.3, 0.2, -2.9);
        let m = Vector2::new(-1.5, 2.5);
        let p = predict(&pose, &m).unwrap();
        let eps = 1e-6;
        for i in 0..3 {
            let mut d = Vector3::zeros();
            d[i] = eps;
            let plus = predict(&(pose + d), &m).unwrap().z;
            let minus = predict(&(pose - d), &m).unwrap().z;
            let numeric = innovation(&plus, &minus) / (2.0 * eps);
            for r in 0..2 {
                assert!((numeric[r] - p.h_pose[(r, i)]).abs() < 1e-6, "pose {r},{i}");
            }
        }
        for i in 0..2 {
            let mut d = Vector2::zeros();
            d[i] = eps;
            let plus = predict(&pose, &(m + d)).unwrap().z;
            let minus = predict(&pose, &(m - d)).unwrap().z;
            let numeric = innovation(&plus, &minus) / (2.0 * eps);
            for r in 0..2 {
                assert!(
                    (numeric[r] - p.h_landmark[(r, i)]).abs() < 1e-6,
                    "landmark {r},{i}"
                );
            }
        }
    }

    #[test]
    fn bearing_innovation_wraps() {
        let nu = innovation(&Vector2::new(1.0, 3.1), &Vector2::new(1.0, -3.1));
        assert!((nu.y - (6.2 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
    }

    #[test]
    fn likelihood_is_capped_at_the_gate() {
        let s = Matrix2::identity();
        let (near, d_near, _) = gated_log_likelihood(&Vector2::new(1.0, 0.0), &s, 9.0).unwrap();
        let (far, d_far, _) = gated_log_likelihood(&Vector2::new(10.0, 0.0), &s, 9.0).unwrap();
        let (farther, _, _) = gated_log_likelihood(&Vector2::new(100.0, 0.0), &s, 9.0).unwrap();
        assert!((d_near - 1.0).abs() < 1e-12 && (d_far - 100.0).abs() < 1e-12);
        assert!(near > far);
        assert_eq!(far, farther);
        assert!(gated_log_likelihood(&Vector2::zeros(), &Matrix2::zeros(), 9.0).is_none());
    }
}
