//! One link's quality from its geometry: path loss -> RSSI -> loss, rate, latency.

use serde::{Deserialize, Serialize};

use super::RadioConfig;
use super::config::RateStep;

/// The quality of the link between two nodes at one tick (symmetric).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Link {
    pub distance_m: f64,
    pub walls: u32,
    /// Received power including shadow fading, dBm.
    pub rssi_dbm: f64,
    /// Up after hysteresis (a down link has loss 1 and rate 0).
    pub up: bool,
    /// Packet loss ratio 0..=1.
    pub loss: f64,
    /// One-hop latency: processing plus serialising one reference frame at `rate_kbps`.
    pub latency_ms: f64,
    /// Payload rate (PHY rate times MAC efficiency), kbit/s.
    pub rate_kbps: f64,
}

impl Link {
    /// A link that carries nothing (cut by a scenario, or a dead node).
    pub fn cut(mut self) -> Self {
        self.up = false;
        self.loss = 1.0;
        self.rate_kbps = 0.0;
        self
    }
}

/// Received power without fading: tx - (PL(d0) + 10 n log10(d/d0) + walls * wall_loss).
/// Distances below the reference distance use the reference loss.
pub fn link_budget(config: &RadioConfig, distance_m: f64, walls: u32) -> f64 {
    let d = distance_m.max(config.reference_distance_m);
    let path_loss_db = config.reference_loss_db
        + 10.0 * config.path_loss_exponent * (d / config.reference_distance_m).log10()
        + f64::from(walls) * config.wall_loss_db;
    config.tx_power_dbm - path_loss_db
}

/// Logistic packet loss versus margin above sensitivity (dB): `loss_at_sensitivity` at 0,
/// 0.5 a few dB below, falling off exponentially above.
pub fn loss_from_margin(config: &RadioConfig, margin_db: f64) -> f64 {
    let p0 = config.loss_at_sensitivity;
    let offset = ((1.0 - p0) / p0).ln();
    1.0 / (1.0 + (margin_db / config.loss_slope_db + offset).exp())
}

/// PHY rate for an RSSI from a table sorted highest threshold first; below every
/// threshold (inside the hysteresis band) the lowest rate.
pub fn rate_for_rssi(table_desc: &[RateStep], rssi_dbm: f64) -> f64 {
    table_desc
        .iter()
        .find(|s| rssi_dbm >= s.min_rssi_dbm)
        .or(table_desc.last())
        .map_or(0.0, |s| s.phy_rate_kbps)
}

/// Fills loss, rate and latency for a link whose RSSI and up state are known.
pub(crate) fn quality(
    config: &RadioConfig,
    table_desc: &[RateStep],
    distance_m: f64,
    walls: u32,
    rssi_dbm: f64,
    up: bool,
) -> Link {
    let link = Link {
        distance_m,
        walls,
        rssi_dbm,
        up,
        loss: 1.0,
        latency_ms: config.hop_processing_ms,
        rate_kbps: 0.0,
    };
    if !up {
        return link;
    }
    let rate_kbps = rate_for_rssi(table_desc, rssi_dbm) * config.mac_efficiency;
    // kbit/s = bit/ms, so bytes * 8 / kbps is milliseconds.
    let serialise_ms = config.reference_frame_bytes * 8.0 / rate_kbps;
    Link {
        loss: loss_from_margin(config, rssi_dbm - config.sensitivity_dbm),
        latency_ms: config.hop_processing_ms + serialise_ms,
        rate_kbps,
        ..link
    }
}
