//! A robot's pose estimate with covariance.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::validate::{covariance, finite};

/// Which map frame a pose or point is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Frame {
    /// The robot's own local SLAM map frame.
    Local,
    /// The merged global map frame (the master's current version).
    Global,
}

/// The robot's estimated pose `map_from_robot` in `frame`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseEstimate {
    pub x_m: f32,
    pub y_m: f32,
    pub theta_rad: f32,
    /// Upper triangle of the 3x3 covariance of (x, y, θ), row-major:
    /// `[xx, xy, xθ, yy, yθ, θθ]` (m², m·rad, rad²).
    pub covariance: [f32; 6],
    pub frame: Frame,
}

impl Message for PoseEstimate {
    const KIND: MessageKind = MessageKind::PoseEstimate;

    fn validate(&self) -> Result<(), WireError> {
        finite("x_m", self.x_m)?;
        finite("y_m", self.y_m)?;
        finite("theta_rad", self.theta_rad)?;
        covariance("covariance", &self.covariance)
    }
}
