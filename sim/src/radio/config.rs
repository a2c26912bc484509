//! Radio model parameters (serde; defaults for 2.4 GHz 802.11g indoors).

use serde::{Deserialize, Serialize};

use super::RadioError;

/// One step of the rate table: the PHY rate used while the RSSI is at least `min_rssi_dbm`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateStep {
    pub min_rssi_dbm: f64,
    pub phy_rate_kbps: f64,
}

/// Everything the radio model needs. All fields have 2.4 GHz defaults; a TOML table may
/// set any subset (`#[serde(default)]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadioConfig {
    /// Transmit power plus both antenna gains, dBm.
    pub tx_power_dbm: f64,
    /// Path loss at the reference distance `reference_distance_m` (2.4 GHz: ~40 dB at 1 m).
    pub reference_loss_db: f64,
    pub reference_distance_m: f64,
    /// Log-distance path-loss exponent (2 = free space; 2.5-3 indoors).
    pub path_loss_exponent: f64,
    /// Attenuation added for every wall the ray between two nodes crosses (3-15 dB).
    pub wall_loss_db: f64,
    /// Receiver sensitivity at the lowest rate, dBm. The link goes down below it.
    pub sensitivity_dbm: f64,
    /// A down link comes back up only at `sensitivity_dbm + hysteresis_db`, so a link at
    /// the edge does not flap.
    pub hysteresis_db: f64,
    /// Packet loss at exactly the sensitivity (802.11 defines sensitivity at 10 % PER).
    pub loss_at_sensitivity: f64,
    /// Width of the logistic loss curve around the sensitivity, dB.
    pub loss_slope_db: f64,
    /// Rate table (any order; the highest step whose threshold the RSSI meets is used).
    pub rate_table: Vec<RateStep>,
    /// Share of the PHY rate left for payload after MAC overhead, 0..=1.
    pub mac_efficiency: f64,
    /// Fixed per-hop processing/queueing delay, ms.
    pub hop_processing_ms: f64,
    /// Frame size used to turn the rate into a serialisation delay, bytes.
    pub reference_frame_bytes: f64,
    /// Standard deviation of log-normal shadow fading, dB (0 = off).
    pub shadow_sigma_db: f64,
    /// Tick-to-tick correlation of the shadow fading of one pair, 0..1 (AR(1) process).
    pub shadow_correlation: f64,
}

impl Default for RadioConfig {
    fn default() -> Self {
        Self {
            tx_power_dbm: 15.0,
            reference_loss_db: 40.0,
            reference_distance_m: 1.0,
            path_loss_exponent: 2.7,
            wall_loss_db: 6.0,
            sensitivity_dbm: -82.0,
            hysteresis_db: 3.0,
            loss_at_sensitivity: 0.1,
            loss_slope_db: 1.0,
            // 802.11g OFDM receiver sensitivities (typical datasheet values).
            rate_table: [
                (-82.0, 6_000.0),
                (-81.0, 9_000.0),
                (-79.0, 12_000.0),
                (-77.0, 18_000.0),
                (-74.0, 24_000.0),
                (-70.0, 36_000.0),
                (-66.0, 48_000.0),
                (-65.0, 54_000.0),
            ]
            .into_iter()
            .map(|(min_rssi_dbm, phy_rate_kbps)| RateStep {
                min_rssi_dbm,
                phy_rate_kbps,
            })
            .collect(),
            mac_efficiency: 0.5,
            hop_processing_ms: 2.0,
            reference_frame_bytes: 1500.0,
            shadow_sigma_db: 0.0,
            shadow_correlation: 0.9,
        }
    }
}

impl RadioConfig {
    /// Parses a TOML table of radio parameters (any subset); errors name the key.
    pub fn from_toml(text: &str) -> Result<Self, RadioError> {
        let config: Self = toml::from_str(text).map_err(|e| RadioError::Config(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks ranges; the error names the offending field.
    pub fn validate(&self) -> Result<(), RadioError> {
        let finite = [
            ("tx_power_dbm", self.tx_power_dbm),
            ("reference_loss_db", self.reference_loss_db),
            ("sensitivity_dbm", self.sensitivity_dbm),
        ];
        for (key, v) in finite {
            if !v.is_finite() {
                return Err(RadioError::invalid(key, "must be finite"));
            }
        }
        let positive = [
            ("reference_distance_m", self.reference_distance_m),
            ("path_loss_exponent", self.path_loss_exponent),
            ("loss_slope_db", self.loss_slope_db),
            ("reference_frame_bytes", self.reference_frame_bytes),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(RadioError::invalid(key, "must be > 0"));
            }
        }
        let non_negative = [
            ("wall_loss_db", self.wall_loss_db),
            ("hysteresis_db", self.hysteresis_db),
            ("hop_processing_ms", self.hop_processing_ms),
            ("shadow_sigma_db", self.shadow_sigma_db),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RadioError::invalid(key, "must be >= 0"));
            }
        }
        if !(self.loss_at_sensitivity > 0.0 && self.loss_at_sensitivity < 1.0) {
            return Err(RadioError::invalid(
                "loss_at_sensitivity",
                "must be in (0, 1)",
            ));
        }
        if !(self.mac_efficiency > 0.0 && self.mac_efficiency <= 1.0) {
            return Err(RadioError::invalid("mac_efficiency", "must be in (0, 1]"));
        }
        if !(0.0..1.0).contains(&self.shadow_correlation) {
            return Err(RadioError::invalid(
                "shadow_correlation",
                "must be in [0, 1)",
            ));
        }
        if self.rate_table.is_empty() {
            return Err(RadioError::invalid("rate_table", "needs at least one step"));
        }
        for (i, step) in self.rate_table.iter().enumerate() {
            if !(step.min_rssi_dbm.is_finite()
                && step.phy_rate_kbps.is_finite()
                && step.phy_rate_kbps > 0.0)
            {
                return Err(RadioError::invalid(
                    "rate_table",
                    format!("step {i}: min_rssi_dbm must be finite and phy_rate_kbps > 0"),
                ));
            }
        }
        Ok(())
    }

    /// The rate table sorted by threshold, highest first (what the model looks up).
    pub(crate) fn sorted_rate_table(&self) -> Vec<RateStep> {
        let mut table = self.rate_table.clone();
        table.sort_by(|a, b| b.min_rssi_dbm.total_cmp(&a.min_rssi_dbm));
        table
    }
}
