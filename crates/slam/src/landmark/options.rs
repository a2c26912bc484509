//! Options of the landmark filter. One default set, physically motivated, for every log.

use super::error::LandmarkError;
use serde::Deserialize;

/// How particles' poses are drawn at an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Proposal {
    /// FastSLAM 1.0: sample from the motion model only.
    FastSlam1,
    /// FastSLAM 2.0: sample from the motion model conditioned on the current observations
    /// of mapped landmarks (far fewer particles are wasted when odometry is poor).
    FastSlam2,
}

/// Wheel/velocity motion noise. Variances grow linearly with the distance driven and the
/// angle turned (a random walk), so the model does not depend on the odometry rate.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionNoise {
    /// Variance of the forward displacement per metre driven [m²/m].
    pub forward_var_per_m: f64,
    /// Variance of the forward displacement per radian turned [m²/rad].
    pub forward_var_per_rad: f64,
    /// Variance of the sideways (slip) displacement per metre driven [m²/m].
    pub lateral_var_per_m: f64,
    /// Variance of the heading change per metre driven [rad²/m].
    pub heading_var_per_m: f64,
    /// Variance of the heading change per radian turned [rad²/rad].
    pub heading_var_per_rad: f64,
}

impl Default for MotionNoise {
    fn default() -> Self {
        // σ ≈ 10 cm after 1 m straight, ≈ 5 cm sideways slip per metre, ≈ 4° of heading per
        // metre and ≈ 10° per radian turned: a differential-drive robot on an indoor floor
        // whose "odometry" may be commanded rather than measured velocities.
        Self {
            forward_var_per_m: 0.01,
            forward_var_per_rad: 0.0005,
            lateral_var_per_m: 0.0025,
            heading_var_per_m: 0.005,
            heading_var_per_rad: 0.03,
        }
    }
}

/// Range-bearing sensor noise: σ_range = `range_sigma_m` + `range_sigma_fraction` · range.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasurementNoise {
    pub range_sigma_m: f64,
    pub range_sigma_fraction: f64,
    pub bearing_sigma_rad: f64,
}

impl Default for MeasurementNoise {
    fn default() -> Self {
        // A camera detecting coded markers: range from apparent size (a few % of range plus
        // a constant), bearing from the pixel column (≈ 2-3°, including time-sync error).
        Self {
            range_sigma_m: 0.1,
            range_sigma_fraction: 0.05,
            bearing_sigma_rad: 0.05,
        }
    }
}

/// All options of the FastSLAM landmark filter.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LandmarkSlamOptions {
    pub num_particles: usize,
    pub proposal: Proposal,
    pub motion: MotionNoise,
    pub measurement: MeasurementNoise,
    /// Resample when N_eff < `resample_neff_fraction` · N.
    pub resample_neff_fraction: f64,
    /// Mahalanobis gate (squared distance, 2 DoF): an observation farther than this from a
    /// particle's prediction does not update that particle's landmark and its weight factor
    /// is capped at the gate's value. 13.8 is the χ²(2) 99.9 % quantile.
    pub gate_mahalanobis_sq: f64,
    /// Observations closer than this are not physical and are skipped (counted).
    pub min_range_m: f64,
    /// Sample the particles' poses (a prediction without observation) after this much
    /// accumulated translation, so the Gaussian motion approximation stays accurate over
    /// long stretches without observations.
    pub max_unsampled_translation_m: f64,
    /// Same for rotation.
    pub max_unsampled_rotation_rad: f64,
    /// Longest interval integrated in one step of the velocity model.
    pub max_integration_step_s: f64,
}

impl Default for LandmarkSlamOptions {
    fn default() -> Self {
        Self {
            num_particles: 100,
            proposal: Proposal::FastSlam2,
            motion: MotionNoise::default(),
            measurement: MeasurementNoise::default(),
            resample_neff_fraction: 0.5,
            gate_mahalanobis_sq: 13.8,
            min_range_m: 0.05,
            max_unsampled_translation_m: 0.25,
            max_unsampled_rotation_rad: 0.25,
            max_integration_step_s: 0.1,
        }
    }
}

fn check(field: &'static str, ok: bool, reason: &str) -> Result<(), LandmarkError> {
    if ok {
        Ok(())
    } else {
        Err(LandmarkError::InvalidOption {
            field,
            reason: reason.to_owned(),
        })
    }
}

fn non_negative(field: &'static str, value: f64) -> Result<(), LandmarkError> {
    check(
        field,
        value.is_finite() && value >= 0.0,
        "must be finite and >= 0",
    )
}

fn positive(field: &'static str, value: f64) -> Result<(), LandmarkError> {
    check(
        field,
        value.is_finite() && value > 0.0,
        "must be finite and > 0",
    )
}

impl LandmarkSlamOptions {
    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), LandmarkError> {
        check(
            "num_particles",
            self.num_particles > 0,
            "must be at least 1",
        )?;
        let m = &self.motion;
        non_negative("motion.forward_var_per_m", m.forward_var_per_m)?;
        non_negative("motion.forward_var_per_rad", m.forward_var_per_rad)?;
        non_negative("motion.lateral_var_per_m", m.lateral_var_per_m)?;
        non_negative("motion.heading_var_per_m", m.heading_var_per_m)?;
        non_negative("motion.heading_var_per_rad", m.heading_var_per_rad)?;
        let z = &self.measurement;
        non_negative("measurement.range_sigma_fraction", z.range_sigma_fraction)?;
        positive("measurement.range_sigma_m", z.range_sigma_m)?;
        positive("measurement.bearing_sigma_rad", z.bearing_sigma_rad)?;
        check(
            "resample_neff_fraction",
            (0.0..=1.0).contains(&self.resample_neff_fraction),
            "must be in [0, 1]",
        )?;
        positive("gate_mahalanobis_sq", self.gate_mahalanobis_sq)?;
        positive("min_range_m", self.min_range_m)?;
        positive(
            "max_unsampled_translation_m",
            self.max_unsampled_translation_m,
        )?;
        positive(
            "max_unsampled_rotation_rad",
            self.max_unsampled_rotation_rad,
        )?;
        positive("max_integration_step_s", self.max_integration_step_s)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        assert_eq!(LandmarkSlamOptions::default().validate(), Ok(()));
    }

    #[test]
    fn invalid_field_is_named() {
        let options = LandmarkSlamOptions {
            measurement: MeasurementNoise {
                bearing_sigma_rad: 0.0,
                ..MeasurementNoise::default()
            },
            ..LandmarkSlamOptions::default()
        };
        let err = options.validate().unwrap_err();
        assert!(
            err.to_string().contains("measurement.bearing_sigma_rad"),
            "{err}"
        );
        let options = LandmarkSlamOptions {
            num_particles: 0,
            ..LandmarkSlamOptions::default()
        };
        assert!(
            options
                .validate()
                .unwrap_err()
                .to_string()
                .contains("num_particles")
        );
    }
}
