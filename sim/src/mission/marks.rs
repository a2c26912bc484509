//! The operator's map marks in the lockstep mission, and what the robots did about them.
//!
//! - [`briefed_marks`]: the site's danger zones (axis-aligned rectangles,
//!   `crate::world::DangerZone`) as an operator who was briefed on the site would mark
//!   them at mission start with the console's only tool, a disc: each rectangle cut into
//!   near-square pieces along its long side, one disc around each piece. At the start
//!   there is no global map yet, so the console marks in the local frame, which every
//!   robot shares only as far as it started at home facing home's heading: the marks are
//!   given relative to home, each disc grown by how far the robots were set down from home
//!   (the offset between a robot's own local frame and home's).
//! - [`MarkPublisher`]: the console at home publishes them on `mark/<id>` through the
//!   simulated mesh at the start and again every [`MARK_REPUBLISH_NS`], like the real
//!   console (docs/console.md "Map marks"), so a robot out of radio range gets them when
//!   it connects.
//! - [`DangerTally`]: ground truth, per robot: time with its footprint over a zone and the
//!   number of entries.

use anyhow::Context;
use meshslam_agent::node::{Outbound, TrafficClass};
use meshslam_slam::Pose2;
use meshslam_wire::keys;
use meshslam_wire::{Envelope, Frame, MapMark, MarkKind, MissionId, NodeId, encode};
use serde::Serialize;

use crate::world::DangerZone;

/// How often the console publishes its live marks again (the real console: 5 s).
pub const MARK_REPUBLISH_NS: u64 = 5_000_000_000;

/// Most discs one rectangle is cut into.
const MAX_DISCS_PER_ZONE: usize = 16;

/// The danger zones as disc marks in home's frame (see the module docs), ids from 1, each
/// disc grown by `margin_m` (by default the farthest any robot starts from home).
#[must_use]
pub fn briefed_marks(zones: &[DangerZone], home: &Pose2, margin_m: f64) -> Vec<MapMark> {
    let home_from_world = home.inverse();
    let mut out = Vec::new();
    for z in zones {
        let (w, h) = (z.max_x_m - z.min_x_m, z.max_y_m - z.min_y_m);
        if !(w.is_finite() && h.is_finite()) || w < 0.0 || h < 0.0 {
            continue;
        }
        let (long, short) = if w >= h { (w, h) } else { (h, w) };
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let pieces = if short > 0.0 {
            ((long / short - 1e-9).ceil() as usize).clamp(1, MAX_DISCS_PER_ZONE)
        } else {
            1
        };
        let piece = long / pieces as f64;
        let radius_m = 0.5 * piece.hypot(short) + margin_m;
        for k in 0..pieces {
            let along = (k as f64 + 0.5) * piece;
            let (x, y) = if w >= h {
                (z.min_x_m + along, 0.5 * (z.min_y_m + z.max_y_m))
            } else {
                (0.5 * (z.min_x_m + z.max_x_m), z.min_y_m + along)
            };
            let (lx, ly) = home_from_world.transform_point(x, y);
            let id = u32::try_from(out.len() + 1).unwrap_or(u32::MAX);
            let mut label = z.label.clone();
            label.truncate(meshslam_wire::msg::mark::MAX_MARK_LABEL_BYTES);
            #[allow(clippy::cast_possible_truncation)]
            out.push(MapMark {
                id,
                kind: MarkKind::DangerZone,
                x_m: lx as f32,
                y_m: ly as f32,
                radius_m: radius_m as f32,
                frame: Frame::Local,
                for_robot: None,
                label,
                removed: false,
            });
        }
    }
    out
}

/// The console's mark publisher: its marks, due at the start and every
/// [`MARK_REPUBLISH_NS`].
#[derive(Debug)]
pub struct MarkPublisher {
    mission: MissionId,
    marks: Vec<MapMark>,
    next_ns: u64,
    seq: u64,
    /// Mark messages published.
    pub published: u64,
}

impl MarkPublisher {
    #[must_use]
    pub fn new(mission: MissionId, marks: Vec<MapMark>) -> Self {
        Self {
            mission,
            marks,
            next_ns: 0,
            seq: 0,
            published: 0,
        }
    }

    #[must_use]
    pub fn marks(&self) -> &[MapMark] {
        &self.marks
    }

    /// The messages due at `now_ns` (every live mark once, when due).
    pub fn due(&mut self, now_ns: u64) -> anyhow::Result<Vec<Outbound>> {
        if self.marks.is_empty() || now_ns < self.next_ns {
            return Ok(Vec::new());
        }
        self.next_ns = now_ns.saturating_add(MARK_REPUBLISH_NS);
        let mut out = Vec::with_capacity(self.marks.len());
        for m in &self.marks {
            let envelope = Envelope::new(NodeId::Console(0), self.seq, now_ns, m.clone());
            self.seq += 1;
            let bytes = encode(&envelope).context("encode a map mark")?;
            out.push(Outbound {
                key: keys::mark(&self.mission, m.id),
                bytes,
                class: TrafficClass::Control,
            });
        }
        self.published += out.len() as u64;
        Ok(out)
    }
}

/// Ground truth of one robot against the site's danger zones.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DangerTally {
    /// Time with the robot's footprint over a zone.
    pub inside_ns: u64,
    /// Times it went from outside every zone to over one.
    pub entries: u64,
    #[serde(skip)]
    inside: bool,
}

impl DangerTally {
    /// One tick of `tick_ns` with the robot (footprint radius `radius_m`) at `pose`.
    pub fn tick(&mut self, zones: &[DangerZone], pose: &Pose2, radius_m: f64, tick_ns: u64) {
        let inside = zones.iter().any(|z| {
            let dx = (z.min_x_m - pose.x_m).max(pose.x_m - z.max_x_m).max(0.0);
            let dy = (z.min_y_m - pose.y_m).max(pose.y_m - z.max_y_m).max(0.0);
            dx.hypot(dy) < radius_m
        });
        if inside {
            self.inside_ns += tick_ns;
            if !self.inside {
                self.entries += 1;
            }
        }
        self.inside = inside;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discs_cover_the_rectangle_in_homes_frame() {
        let zone = DangerZone {
            label: "gas".into(),
            min_x_m: 10.0,
            min_y_m: 1.0,
            max_x_m: 11.0,
            max_y_m: 3.0,
        };
        let home = Pose2::new(2.0, 1.0, std::f64::consts::FRAC_PI_2);
        let marks = briefed_marks(std::slice::from_ref(&zone), &home, 0.5);
        assert_eq!(marks.len(), 2);
        // Every point of the rectangle lies in some disc (placed back in the world).
        for i in 0..=20 {
            for j in 0..=40 {
                let (x, y) = (10.0 + f64::from(i) * 0.05, 1.0 + f64::from(j) * 0.05);
                let covered = marks.iter().any(|m| {
                    let (wx, wy) = home.transform_point(f64::from(m.x_m), f64::from(m.y_m));
                    (wx - x).hypot(wy - y) <= f64::from(m.radius_m) - 0.5 + 1e-4
                });
                assert!(covered, "({x}, {y}) not covered");
            }
        }
    }

    #[test]
    fn tally_counts_time_and_entries() {
        let zone = [DangerZone {
            label: String::new(),
            min_x_m: 0.0,
            min_y_m: 0.0,
            max_x_m: 1.0,
            max_y_m: 1.0,
        }];
        let mut t = DangerTally::default();
        for x in [-1.0, -0.1, 0.5, 2.0, 1.1] {
            t.tick(&zone, &Pose2::new(x, 0.5, 0.0), 0.25, 10);
        }
        assert_eq!((t.inside_ns, t.entries), (30, 2));
    }
}
