//! The simulator's sensor bus: what the simulator sends each agent (its sensor readings)
//! and what the agent sends back (its wheel command). It runs on its own Zenoh session
//! (or in-process channel) that link impairment never touches: only mesh traffic is
//! impaired. Readings reuse the mesh DTOs.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::msg::ooi::OoiKind;
use crate::msg::sensor::{Gyro, LaserScan, Odometry, Sonar};
use crate::msg::status::{LinkSummary, validate_links};
use crate::validate::{finite, in_range, max_len};

/// Most blobs one camera frame may carry.
pub const MAX_BLOBS: usize = 32;
/// Most edge points one blob may carry.
pub const MAX_BLOB_POINTS: usize = 512;

/// The edge points of one object's blob in a camera image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraBlob {
    pub kind: OoiKind,
    /// (column, row) in pixels, row 0 at the top.
    pub edge_points_px: Vec<[f32; 2]>,
    /// The object's physical width, which the classifier knows per kind.
    pub object_width_m: f32,
}

/// Everything one robot's sensors produced at one simulator tick (`stamp_ns` in the
/// envelope is the tick's simulated time).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorFrame {
    /// Simulator tick number (lockstep: the agent answers with the same tick).
    pub tick: u64,
    pub odometry: Option<Odometry>,
    pub gyro: Option<Gyro>,
    pub scan: Option<LaserScan>,
    pub sonar: Option<Sonar>,
    pub blobs: Vec<CameraBlob>,
    /// Battery charge, 0..=100 %.
    pub battery_pct: f32,
    /// What the robot's mesh radio reports of its links this tick (the simulator's radio
    /// model plays the radio's driver); `None` when there is no report.
    pub radio_links: Option<Vec<LinkSummary>>,
}

impl Message for SensorFrame {
    const KIND: MessageKind = MessageKind::SensorFrame;

    fn validate(&self) -> Result<(), WireError> {
        if let Some(o) = &self.odometry {
            o.validate()?;
        }
        if let Some(g) = &self.gyro {
            g.validate()?;
        }
        if let Some(s) = &self.scan {
            s.validate()?;
        }
        if let Some(s) = &self.sonar {
            s.validate()?;
        }
        max_len("blobs", self.blobs.len(), MAX_BLOBS)?;
        for b in &self.blobs {
            max_len(
                "blobs.edge_points_px",
                b.edge_points_px.len(),
                MAX_BLOB_POINTS,
            )?;
            finite("blobs.object_width_m", b.object_width_m)?;
            for p in &b.edge_points_px {
                finite("blobs.edge_points_px", p[0])?;
                finite("blobs.edge_points_px", p[1])?;
            }
        }
        if let Some(links) = &self.radio_links {
            validate_links("radio_links", links)?;
        }
        in_range("battery_pct", self.battery_pct, 0.0, 100.0)
    }
}

/// The agent's wheel command for the next tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionRequest {
    /// The tick this answers (lockstep).
    pub tick: u64,
    pub v_mps: f32,
    pub omega_radps: f32,
}

impl Message for MotionRequest {
    const KIND: MessageKind = MessageKind::MotionRequest;

    fn validate(&self) -> Result<(), WireError> {
        in_range("v_mps", self.v_mps, -10.0, 10.0)?;
        in_range("omega_radps", self.omega_radps, -20.0, 20.0)
    }
}
