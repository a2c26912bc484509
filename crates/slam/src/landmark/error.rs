//! Errors of the landmark filter.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum LandmarkError {
    #[error("invalid landmark SLAM option `{field}`: {reason}")]
    InvalidOption { field: &'static str, reason: String },
    #[error("input stamp {stamp_ns} ns is older than the previous input at {previous_ns} ns")]
    NonMonotonicStamp { previous_ns: u64, stamp_ns: u64 },
    #[error("non-finite velocity input at {stamp_ns} ns: v = {v_mps} m/s, ω = {omega_radps} rad/s")]
    NonFiniteVelocity {
        stamp_ns: u64,
        v_mps: f64,
        omega_radps: f64,
    },
}
