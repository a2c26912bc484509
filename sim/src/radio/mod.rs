//! Radio model: log-distance path loss plus per-wall attenuation along the ray between two
//! nodes, turned into RSSI, up/down (with hysteresis), loss, latency and rate for every
//! pair, every tick; multi-hop reachability through routers. See docs/radio.md.

mod config;
mod environment;
mod link;
mod model;
mod topology;
mod wire;

pub use config::{RadioConfig, RateStep};
pub use environment::{OpenSpace, RadioEnvironment, WallSegments};
pub use link::{Link, link_budget, loss_from_margin, rate_for_rssi};
pub use model::{LinkTable, RadioModel, pair_index};
pub use topology::{Route, Topology};
pub use wire::to_link_quality;

/// Errors of the radio model: bad configuration or inputs, naming what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum RadioError {
    #[error("radio config: {0}")]
    Config(String),
    #[error("radio config: `{key}` {reason}")]
    Invalid { key: &'static str, reason: String },
    #[error("node {index}: position {position_m:?} is not finite")]
    BadPosition { index: usize, position_m: [f64; 2] },
    #[error("{what}: expected {expected} entries, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
}

impl RadioError {
    pub(crate) fn invalid(key: &'static str, reason: impl Into<String>) -> Self {
        Self::Invalid {
            key,
            reason: reason.into(),
        }
    }
}

#[cfg(test)]
mod tests;
