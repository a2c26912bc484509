//! One landmark's Gaussian estimate (a 2x2 EKF), as held by a particle.

use nalgebra::{Matrix2, Vector2, Vector3};

use super::measurement::{self, RangeBearing};

/// Mean and covariance of one landmark in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkEstimate {
    pub mean_m: Vector2<f64>,
    pub covariance_m2: Matrix2<f64>,
    /// Number of observations fused (including the initialising one).
    pub num_observations: u32,
}

/// Outcome of fusing one observation into a landmark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EkfUpdate {
    /// Fused; the gated log-likelihood of the observation.
    Fused { log_likelihood: f64 },
    /// Beyond the Mahalanobis gate: not fused; the (capped) log-likelihood.
    Rejected { log_likelihood: f64 },
    /// Numerically degenerate (landmark at the robot, or S not positive definite).
    Degenerate,
}

impl LandmarkEstimate {
    /// From plain numbers (as a message carries them): mean (x, y) in m and the upper
    /// triangle `[xx, xy, yy]` of the covariance in m².
    #[must_use]
    pub fn from_parts(
        x_m: f64,
        y_m: f64,
        covariance_upper_m2: [f64; 3],
        num_observations: u32,
    ) -> Self {
        let [xx, xy, yy] = covariance_upper_m2;
        Self {
            mean_m: Vector2::new(x_m, y_m),
            covariance_m2: Matrix2::new(xx, xy, xy, yy),
            num_observations,
        }
    }

    /// The upper triangle `[xx, xy, yy]` of the covariance (m²).
    #[must_use]
    pub fn covariance_upper_m2(&self) -> [f64; 3] {
        let p = &self.covariance_m2;
        [p[(0, 0)], p[(0, 1)], p[(1, 1)]]
    }

    /// Initialises from one observation by the inverse measurement model:
    /// `m = g⁻¹(x, z)`, `Σ = H⁻¹ Q H⁻ᵀ` with `H = ∂h/∂m` at the new mean.
    #[must_use]
    pub fn from_observation(
        pose: &Vector3<f64>,
        z: &RangeBearing,
        q: &Matrix2<f64>,
    ) -> Option<Self> {
        let mean_m = measurement::landmark_from(pose, z);
        let h = measurement::predict(pose, &mean_m)?.h_landmark;
        let h_inv = h.try_inverse()?;
        let covariance_m2 = symmetric(&(h_inv * q * h_inv.transpose()));
        Some(Self {
            mean_m,
            covariance_m2,
            num_observations: 1,
        })
    }

    /// EKF update with the observation `z` taken from `pose` (Joseph form, symmetrised).
    pub fn update(
        &mut self,
        pose: &Vector3<f64>,
        z: &RangeBearing,
        q: &Matrix2<f64>,
        gate_sq: f64,
    ) -> EkfUpdate {
        let Some(prediction) = measurement::predict(pose, &self.mean_m) else {
            return EkfUpdate::Degenerate;
        };
        let h = prediction.h_landmark;
        let s = h * self.covariance_m2 * h.transpose() + q;
        let nu = measurement::innovation(&z.as_vector(), &prediction.z);
        let Some((log_likelihood, d_sq, s_inv)) =
            measurement::gated_log_likelihood(&nu, &s, gate_sq)
        else {
            return EkfUpdate::Degenerate;
        };
        if d_sq > gate_sq {
            return EkfUpdate::Rejected { log_likelihood };
        }
        let k = self.covariance_m2 * h.transpose() * s_inv;
        let i_kh = Matrix2::identity() - k * h;
        self.mean_m += k * nu;
        self.covariance_m2 =
            symmetric(&(i_kh * self.covariance_m2 * i_kh.transpose() + k * q * k.transpose()));
        self.num_observations = self.num_observations.saturating_add(1);
        EkfUpdate::Fused { log_likelihood }
    }
}

pub(crate) fn symmetric(m: &Matrix2<f64>) -> Matrix2<f64> {
    (m + m.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_observations_shrink_covariance_and_converge() {
        let q = Matrix2::new(0.01, 0.0, 0.0, 0.0025);
        let truth = Vector2::new(2.0, 1.0);
        let pose_a = Vector3::new(0.0, 0.0, 0.0);
        let obs = |pose: &Vector3<f64>, dr: f64, db: f64| {
            let p = measurement::predict(pose, &truth).unwrap().z;
            RangeBearing {
                landmark_id: 7,
                range_m: p.x + dr,
                bearing_rad: p.y + db,
            }
        };
        let mut lm =
            LandmarkEstimate::from_observation(&pose_a, &obs(&pose_a, 0.2, 0.0), &q).unwrap();
        let initial_error = (lm.mean_m - truth).norm();
        let initial_trace = lm.covariance_m2.trace();
        let pose_b = Vector3::new(2.0, -1.0, 1.2);
        for i in 0..20 {
            let pose = if i % 2 == 0 { pose_a } else { pose_b };
            let sign = if i % 3 == 0 { 1.0 } else { -0.5 };
            let r = lm.update(&pose, &obs(&pose, 0.02 * sign, 0.01 * sign), &q, 13.8);
            assert!(matches!(r, EkfUpdate::Fused { .. }), "{r:?}");
        }
        assert!((lm.mean_m - truth).norm() < initial_error / 4.0);
        assert!(lm.covariance_m2.trace() < initial_trace / 10.0);
        assert_eq!(lm.num_observations, 21);
    }

    #[test]
    fn outlier_is_rejected_without_changing_the_estimate() {
        let q = Matrix2::new(0.01, 0.0, 0.0, 0.0025);
        let pose = Vector3::new(0.0, 0.0, 0.0);
        let z = RangeBearing {
            landmark_id: 1,
            range_m: 2.0,
            bearing_rad: 0.0,
        };
        let mut lm = LandmarkEstimate::from_observation(&pose, &z, &q).unwrap();
        let before = lm.clone();
        let wild = RangeBearing {
            landmark_id: 1,
            range_m: 2.0,
            bearing_rad: 1.5,
        };
        assert!(matches!(
            lm.update(&pose, &wild, &q, 13.8),
            EkfUpdate::Rejected { .. }
        ));
        assert_eq!(lm, before);
    }
}
