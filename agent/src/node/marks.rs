//! The operator's map marks as the robot holds them (`mark/<id>`, docs/console.md "Map
//! marks"): the live marks by id, a newer message replacing an older one and a removal
//! (`removed = true`) deleting it; at most [`MarkOptions::max_marks`] (a new id beyond the
//! limit is refused, counted and logged at WARN).
//!
//! What the robot does with them: danger zones become keep-out discs of its planner
//! ([`Marks::keep_out_local`]), in its local frame. A mark in the local frame is taken as
//! it is; one in the global frame is placed with the node's `global_from_local`, and while
//! the robot has none (no master merged it yet) it cannot be placed: it waits, counted in
//! [`MarkCounters::pending_global`]. Goals, docks and home are held but not acted on (a
//! goal for this robot is not turned into a go-to: the operator's `GoTo` command does that).

use std::collections::BTreeMap;

use meshslam_slam::Pose2;
use meshslam_slam::explore::KeepOutDisc;
use meshslam_wire::{Frame, MapMark, MarkKind, NodeId};

/// Limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MarkOptions {
    /// Most live marks held; a mark with a new id beyond this is refused.
    pub max_marks: usize,
}

impl Default for MarkOptions {
    fn default() -> Self {
        Self { max_marks: 256 }
    }
}

/// Counters for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MarkCounters {
    /// Mark messages taken (new, repeated or removals).
    pub received: u64,
    /// Marks deleted by a removal.
    pub removed: u64,
    /// New marks refused because [`MarkOptions::max_marks`] were held.
    pub over_limit: u64,
    /// Live danger zones the planner avoids now (after the last [`Marks::keep_out_local`]).
    pub danger_zones_applied: u64,
    /// Live danger zones in the global frame that cannot be placed yet (no
    /// `global_from_local`), at the last [`Marks::keep_out_local`].
    pub pending_global: u64,
}

/// Why a mark message was refused (the node counts it as a rejected message).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MarkRejected {
    #[error("the mark's id {mark} is not the key's {key}")]
    IdMismatch { key: u32, mark: u32 },
    #[error("marks come from consoles, not {0}")]
    NotConsole(NodeId),
    #[error("{0} marks held already (the limit): a new one is refused")]
    OverLimit(usize),
}

/// See the module docs.
#[derive(Debug, Default)]
pub struct Marks {
    options: MarkOptions,
    live: BTreeMap<u32, MapMark>,
    counters: MarkCounters,
    /// WARN once per stretch at the limit (cleared when a removal makes room).
    warned_full: bool,
}

impl Marks {
    pub fn new(options: MarkOptions) -> Self {
        Self {
            options,
            ..Self::default()
        }
    }

    /// A mark that arrived on `mark/<key_id>` from `sender` (decoded and validated by the
    /// wire crate).
    pub fn on_mark(
        &mut self,
        key_id: u32,
        sender: NodeId,
        mark: MapMark,
    ) -> Result<(), MarkRejected> {
        if mark.id != key_id {
            return Err(MarkRejected::IdMismatch {
                key: key_id,
                mark: mark.id,
            });
        }
        if !matches!(sender, NodeId::Console(_)) {
            return Err(MarkRejected::NotConsole(sender));
        }
        self.counters.received += 1;
        if mark.removed {
            if self.live.remove(&mark.id).is_some() {
                self.counters.removed += 1;
                self.warned_full = false;
                tracing::debug!(id = mark.id, "map mark removed");
            }
            return Ok(());
        }
        if !self.live.contains_key(&mark.id) && self.live.len() >= self.options.max_marks {
            self.counters.over_limit += 1;
            if !self.warned_full {
                self.warned_full = true;
                tracing::warn!(
                    limit = self.options.max_marks,
                    id = mark.id,
                    "map mark limit reached: new marks are refused until some are removed"
                );
            }
            return Err(MarkRejected::OverLimit(self.options.max_marks));
        }
        if self.live.insert(mark.id, mark).is_none() {
            tracing::debug!("map mark added");
        }
        Ok(())
    }

    /// The live marks by id.
    pub fn live(&self) -> &BTreeMap<u32, MapMark> {
        &self.live
    }

    pub fn counters(&self) -> MarkCounters {
        self.counters
    }

    /// The live danger zones as keep-out discs in the robot's local frame (see the module
    /// docs); updates [`MarkCounters::danger_zones_applied`] and
    /// [`MarkCounters::pending_global`].
    pub fn keep_out_local(&mut self, global_from_local: Option<Pose2>) -> Vec<KeepOutDisc> {
        let (discs, pending) = self.danger_discs(Frame::Local, global_from_local);
        self.counters.danger_zones_applied = discs.len() as u64;
        self.counters.pending_global = pending;
        discs
    }

    /// The live danger zones in the global frame (the master's task split on the global
    /// map); local-frame marks are placed with this robot's `global_from_local` and left
    /// out without it.
    pub fn keep_out_global(&self, global_from_local: Option<Pose2>) -> Vec<KeepOutDisc> {
        self.danger_discs(Frame::Global, global_from_local).0
    }

    /// The danger zones in frame `into`, and how many could not be placed there.
    fn danger_discs(
        &self,
        into: Frame,
        global_from_local: Option<Pose2>,
    ) -> (Vec<KeepOutDisc>, u64) {
        let mut discs = Vec::new();
        let mut unplaced = 0u64;
        for m in self.live.values() {
            if m.kind != MarkKind::DangerZone {
                continue;
            }
            let (x, y) = (f64::from(m.x_m), f64::from(m.y_m));
            let at = match (m.frame, into, global_from_local) {
                (Frame::Local, Frame::Local, _) | (Frame::Global, Frame::Global, _) => (x, y),
                (Frame::Global, Frame::Local, Some(g)) => g.inverse().transform_point(x, y),
                (Frame::Local, Frame::Global, Some(g)) => g.transform_point(x, y),
                (_, _, None) => {
                    unplaced += 1;
                    continue;
                }
            };
            discs.push(KeepOutDisc {
                x_m: at.0,
                y_m: at.1,
                radius_m: f64::from(m.radius_m),
            });
        }
        (discs, unplaced)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshslam_wire::RobotId;

    fn danger(id: u32, frame: Frame) -> MapMark {
        MapMark {
            id,
            kind: MarkKind::DangerZone,
            x_m: 2.0,
            y_m: 1.0,
            radius_m: 0.5,
            frame,
            for_robot: None,
            label: String::new(),
            removed: false,
        }
    }

    const CONSOLE: NodeId = NodeId::Console(0);

    #[test]
    fn local_and_global_marks_pending_and_placed() {
        let mut m = Marks::default();
        m.on_mark(1, CONSOLE, danger(1, Frame::Local)).unwrap();
        m.on_mark(2, CONSOLE, danger(2, Frame::Global)).unwrap();
        let discs = m.keep_out_local(None);
        assert_eq!(discs.len(), 1);
        assert_eq!(m.counters().pending_global, 1);
        // The local frame sits 1 m along x in the global one: (2, 1) global is (1, 1) local.
        let discs = m.keep_out_local(Some(Pose2::new(1.0, 0.0, 0.0)));
        assert_eq!(m.counters().pending_global, 0);
        assert_eq!(discs.len(), 2);
        assert!((discs[1].x_m - 1.0).abs() < 1e-9 && (discs[1].y_m - 1.0).abs() < 1e-9);
    }

    #[test]
    fn refuses_beyond_the_limit_and_bad_senders() {
        let mut m = Marks::new(MarkOptions { max_marks: 2 });
        m.on_mark(1, CONSOLE, danger(1, Frame::Local)).unwrap();
        m.on_mark(2, CONSOLE, danger(2, Frame::Local)).unwrap();
        // A repeat of a held id is fine at the limit; a new id is not.
        m.on_mark(2, CONSOLE, danger(2, Frame::Local)).unwrap();
        assert_eq!(
            m.on_mark(3, CONSOLE, danger(3, Frame::Local)),
            Err(MarkRejected::OverLimit(2))
        );
        assert_eq!(m.counters().over_limit, 1);
        assert!(matches!(
            m.on_mark(4, NodeId::Robot(RobotId(2)), danger(4, Frame::Local)),
            Err(MarkRejected::NotConsole(_))
        ));
        assert!(matches!(
            m.on_mark(5, CONSOLE, danger(6, Frame::Local)),
            Err(MarkRejected::IdMismatch { .. })
        ));
        let mut gone = danger(1, Frame::Local);
        gone.removed = true;
        m.on_mark(1, CONSOLE, gone).unwrap();
        m.on_mark(3, CONSOLE, danger(3, Frame::Local)).unwrap();
        assert_eq!(m.live().keys().copied().collect::<Vec<_>>(), vec![2, 3]);
        assert_eq!(m.counters().removed, 1);
    }
}
