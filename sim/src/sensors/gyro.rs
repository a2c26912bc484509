//! A yaw-rate gyro: true rate + bias + white noise; the bias starts at `bias_radps` and
//! random-walks with `bias_walk_radps_per_sqrt_s`.

use meshslam_slam::GyroInput;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::gaussian;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroParams {
    pub noise_std_radps: f64,
    pub bias_radps: f64,
    pub bias_walk_radps_per_sqrt_s: f64,
}

impl Default for GyroParams {
    /// A MEMS gyro: 0.005 rad/s noise, 0.002 rad/s turn-on bias, slow bias walk.
    fn default() -> Self {
        Self {
            noise_std_radps: 0.005,
            bias_radps: 0.002,
            bias_walk_radps_per_sqrt_s: 1e-5,
        }
    }
}

/// A gyro with its current bias.
#[derive(Debug, Clone, PartialEq)]
pub struct Gyro {
    params: GyroParams,
    bias_radps: f64,
}

impl Gyro {
    #[must_use]
    pub fn new(params: GyroParams) -> Self {
        Self {
            params,
            bias_radps: params.bias_radps,
        }
    }

    /// The current bias (ground truth).
    #[must_use]
    pub fn bias_radps(&self) -> f64 {
        self.bias_radps
    }

    /// A reading of the true yaw rate, `dt_s` after the previous one.
    pub fn read(
        &mut self,
        true_yaw_rate_radps: f64,
        dt_s: f64,
        stamp_ns: u64,
        rng: &mut impl Rng,
    ) -> GyroInput {
        self.bias_radps += gaussian(
            rng,
            self.params.bias_walk_radps_per_sqrt_s * dt_s.max(0.0).sqrt(),
        );
        let noise = gaussian(rng, self.params.noise_std_radps);
        GyroInput {
            stamp_ns,
            yaw_rate_radps: true_yaw_rate_radps + self.bias_radps + noise,
        }
    }
}
