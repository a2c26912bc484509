//! The operator's map marks as the robot holds them (`mark/<id>`, docs/console.md "Map
//! marks"): the live marks by id, a newer message replacing an older one and a removal
//! (`removed = true`) deleting it; at most [`MarkOptions::max_marks`] (a new id beyond the
//! limit is refused, counted and logged at WARN).
//!
//! Placing a mark: one in the local frame is taken as it is; one in the global frame is
//! placed with the node's `global_from_local`, and while the robot has none (no master
//! merged it yet) it cannot be placed: it waits, counted as pending, and counts once it
//! can be placed. What the robot does with each kind:
//!
//! - **Danger zone**: a keep-out disc of its planner ([`Marks::keep_out_local`]), in its
//!   local frame, and of the master's task split ([`Marks::keep_out_global`]); for every
//!   robot whatever `for_robot` says.
//! - **Home** (`for_robot` this robot or none): where returning home goes, in place of the
//!   local origin ([`Marks::return_point_local`]). Of several, the newest (highest id) that
//!   can be placed; while none can, the local origin as before.
//! - **Dock** (`for_robot` this robot or none): when the robot returns home and docks can
//!   be placed, it goes to the nearest of home (the home mark or the origin) and the docks,
//!   by straight-line distance from where it stands when the return starts (a robot sent
//!   back to recharge wants the nearest dock; home wins a tie). The choice is kept for the
//!   return, and made again when a home or dock mark is added, moved or removed, becomes
//!   placeable, or the operator sends another command.
//! - **Goal** with `for_robot` this robot: the robot goes there as if the operator had
//!   sent `GoTo` to that point (the same go-to mode, path and arrival: it stops there and
//!   holds it), started when the mark arrives or moves ([`GoalChange::New`]; the console
//!   publishing an unchanged mark again every 5 s starts nothing). A global-frame goal
//!   waits until the robot can place it, and is then placed again at every plan like a
//!   commanded point. The newest instruction wins: a later operator command (any the
//!   command state takes: mission command, teleop, e-stop) ends the goal's hold, and a
//!   later goal mark replaces an earlier one (while the later one waits to be placed,
//!   the robot goes on to the earlier one). Removing the goal mark the robot is going to
//!   or holding (or giving it to another robot), on the way or arrived, sends the robot
//!   back to exploring ([`GoalChange::Withdrawn`]); after an operator command took over,
//!   removing it changes nothing. A goal the robot cannot take when
//!   it is to start (e-stopped, driven by hand right now, a replay) is dropped.
//! - Goals for another robot are ignored. A goal with no `for_robot` ("any robot") is
//!   held, and acted on by the robot the current master's task split hands it to
//!   ([`super::assignment`]; counted in [`MarkCounters::goals_unassigned`] while live):
//!   [`Marks::on_assigned_goals`] makes it this robot's goal exactly as if the mark named
//!   it (same go-to, hold, override and withdrawal), with the master's point for it in
//!   the local frame when the robot cannot place a global mark itself yet. The robot
//!   lets it go when the master hands it to another robot, and declines it (until the
//!   mark moves) once an operator command took the robot off it, so the master passes
//!   it on. While the robot has its own goal mark, it takes none for any robot. Without a
//!   master, or while no robot is placed, nobody takes it: it stays held.

use std::collections::BTreeMap;

use meshslam_slam::Pose2;
use meshslam_slam::explore::KeepOutDisc;
use meshslam_wire::{Frame, MapMark, MarkKind, NodeId, RobotId};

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
    /// Goal marks for this robot taken as its instruction (arrived, or moved).
    pub goals_taken: u64,
    /// Goals the robot started going to (placed in its local frame, taken by the command
    /// state).
    pub goals_started: u64,
    /// Goals dropped because the command state refused the go-to (e-stopped, driven by
    /// hand, a replay).
    pub goals_refused: u64,
    /// Goals removed (or given to another robot) while the robot was going to or holding
    /// them.
    pub goals_withdrawn: u64,
    /// Goals whose hold a later operator command ended.
    pub goals_overridden: u64,
    /// 1 while the robot's goal is in the global frame and cannot be placed yet.
    pub goal_pending_global: u64,
    /// Live goal marks for no robot in particular (the master's task split hands them
    /// out).
    pub goals_unassigned: u64,
    /// Goals for any robot the master handed to this robot and it took.
    pub any_goals_taken: u64,
    /// Goals for any robot this robot let go because the master handed them to another.
    pub any_goals_handed_over: u64,
    /// Goals for any robot an operator command took this robot off (declined from then
    /// on, until the mark moves).
    pub any_goals_declined: u64,
    /// Returns home that went to a home or dock mark (one per choice).
    pub returns_to_marks: u64,
    /// Returns home that went to the local origin (no home or dock mark placed).
    pub returns_to_origin: u64,
    /// This robot's home and dock marks in the global frame that could not be placed, at
    /// the last return-home choice.
    pub home_pending_global: u64,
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

/// What a mark message changed about this robot's goal (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalChange {
    /// Nothing.
    None,
    /// A goal mark for this robot arrived or moved: the robot's instruction now, started
    /// by [`Marks::goal_to_start`] as soon as it can be placed.
    New,
    /// The robot's goal mark was removed or is no longer its goal; `started`: the robot
    /// was going there (or holding it), so it goes back to exploring.
    Withdrawn { started: bool },
}

/// A goal to start: the point in the robot's local frame, and in the global frame when
/// the mark was given there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalStart {
    pub id: u32,
    pub local_m: (f64, f64),
    pub global_m: Option<(f64, f64)>,
}

/// Where a return home goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReturnTarget {
    /// The local origin, where the robot started.
    Origin,
    Home(u32),
    Dock(u32),
}

/// The return-home target chosen, and what it was chosen from.
#[derive(Debug, Clone, PartialEq, Eq)]
struct ReturnChoice {
    target: ReturnTarget,
    generation: u64,
    /// Ids of the home and dock marks that could be placed then.
    placed: Vec<u32>,
}

/// See the module docs.
#[derive(Debug)]
pub struct Marks {
    robot: RobotId,
    options: MarkOptions,
    live: BTreeMap<u32, MapMark>,
    counters: MarkCounters,
    /// WARN once per stretch at the limit (cleared when a removal makes room).
    warned_full: bool,
    /// The goal mark that is the robot's instruction (the newest), and whether its go-to
    /// started (false: waiting to be placed).
    goal: Option<(u32, bool)>,
    /// The goal mark whose go-to the robot is on (or holding): the instruction once
    /// started, or an older one while a newer instruction waits to be placed.
    driving: Option<u32>,
    /// The goal mark for any robot the master handed to this robot, with the master's
    /// point for it in the local frame (None once the mark moved, until the next round).
    assigned_any: Option<(u32, Option<(f64, f64)>)>,
    /// Goals for any robot an operator command took this robot off: not taken again until
    /// the mark moves or goes.
    declined_any: std::collections::BTreeSet<u32>,
    /// Bumped when one of this robot's home or dock marks is added, moved or removed.
    home_generation: u64,
    return_choice: Option<ReturnChoice>,
}

/// Whether two versions of a mark (or none) tell the robot the same.
fn same_place(a: Option<&MapMark>, b: Option<&MapMark>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => {
            a.kind == b.kind
                && a.frame == b.frame
                && a.for_robot == b.for_robot
                && a.x_m.to_bits() == b.x_m.to_bits()
                && a.y_m.to_bits() == b.y_m.to_bits()
        }
        _ => false,
    }
}

/// A mark's point in frame `into`, or None when it cannot be placed there.
fn place(m: &MapMark, into: Frame, global_from_local: Option<Pose2>) -> Option<(f64, f64)> {
    let (x, y) = (f64::from(m.x_m), f64::from(m.y_m));
    match (m.frame, into, global_from_local) {
        (Frame::Local, Frame::Local, _) | (Frame::Global, Frame::Global, _) => Some((x, y)),
        (Frame::Global, Frame::Local, Some(g)) => Some(g.inverse().transform_point(x, y)),
        (Frame::Local, Frame::Global, Some(g)) => Some(g.transform_point(x, y)),
        (_, _, None) => None,
    }
}

impl Marks {
    /// The marks as robot `robot` holds them.
    pub fn new(robot: RobotId, options: MarkOptions) -> Self {
        Self {
            robot,
            options,
            live: BTreeMap::new(),
            counters: MarkCounters::default(),
            warned_full: false,
            goal: None,
            driving: None,
            assigned_any: None,
            declined_any: std::collections::BTreeSet::new(),
            home_generation: 0,
            return_choice: None,
        }
    }

    /// A goal mark for this robot: named for it, or for any robot and handed to it.
    fn is_my_goal(&self, m: &MapMark) -> bool {
        m.kind == MarkKind::Goal
            && (m.for_robot == Some(self.robot)
                || (m.for_robot.is_none() && self.assigned_any.is_some_and(|(id, _)| id == m.id)))
    }

    /// A goal mark for no robot in particular.
    fn is_any_goal(m: &MapMark) -> bool {
        m.kind == MarkKind::Goal && m.for_robot.is_none()
    }

    /// A home or dock mark that counts for this robot.
    fn is_my_home_or_dock(&self, m: &MapMark) -> bool {
        matches!(m.kind, MarkKind::Home | MarkKind::Dock)
            && m.for_robot.is_none_or(|r| r == self.robot)
    }

    /// A mark that arrived on `mark/<key_id>` from `sender` (decoded and validated by the
    /// wire crate), and what it changed about this robot's goal.
    pub fn on_mark(
        &mut self,
        key_id: u32,
        sender: NodeId,
        mark: MapMark,
    ) -> Result<GoalChange, MarkRejected> {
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
        tracing::trace!(id = mark.id, kind = ?mark.kind, removed = mark.removed, "map mark");
        let id = mark.id;
        let before = self.live.get(&id).cloned();
        if mark.removed {
            if self.live.remove(&id).is_some() {
                self.counters.removed += 1;
                self.warned_full = false;
                tracing::debug!(id, "map mark removed");
            }
        } else {
            if before.is_none() && self.live.len() >= self.options.max_marks {
                self.counters.over_limit += 1;
                if !self.warned_full {
                    self.warned_full = true;
                    tracing::warn!(
                        limit = self.options.max_marks,
                        id,
                        "map mark limit reached: new marks are refused until some are removed"
                    );
                }
                return Err(MarkRejected::OverLimit(self.options.max_marks));
            }
            if before.is_none() {
                tracing::debug!(id, kind = ?mark.kind, "map mark added");
            }
            self.live.insert(id, mark);
        }
        let after = self.live.get(&id);
        let unchanged = same_place(before.as_ref(), after);
        if !unchanged {
            // Moved, re-addressed or gone: a new instruction for everyone.
            self.declined_any.remove(&id);
            match (&mut self.assigned_any, after) {
                (Some((a, point)), Some(m)) if *a == id && Self::is_any_goal(m) => *point = None,
                (Some((a, _)), _) if *a == id => self.assigned_any = None,
                _ => {}
            }
        }
        if !unchanged
            && (before.as_ref().is_some_and(|m| self.is_my_home_or_dock(m))
                || after.is_some_and(|m| self.is_my_home_or_dock(m)))
        {
            self.home_generation += 1;
        }
        self.counters.goals_unassigned = self
            .live
            .values()
            .filter(|m| m.kind == MarkKind::Goal && m.for_robot.is_none())
            .count() as u64;
        let mine_now = after.is_some_and(|m| self.is_my_goal(m));
        if mine_now && !unchanged {
            if after.is_some_and(|m| m.for_robot == Some(self.robot)) {
                // Its own goal mark outranks a goal for any robot it took.
                self.assigned_any = None;
            }
            self.goal = Some((id, false));
            self.counters.goals_taken += 1;
            tracing::debug!(id, "goal mark for this robot: its instruction now");
            return Ok(GoalChange::New);
        }
        if mine_now {
            return Ok(GoalChange::None);
        }
        let change = self.release_goal(id);
        match change {
            GoalChange::Withdrawn { started: true } => {
                self.counters.goals_withdrawn += 1;
                tracing::debug!(id, "goal mark withdrawn on the way (or there)");
            }
            GoalChange::Withdrawn { started: false } => {
                tracing::debug!(id, "goal mark withdrawn before it could be placed");
            }
            GoalChange::None | GoalChange::New => {}
        }
        Ok(change)
    }

    /// Mark `id` is no longer this robot's goal: forget it as the goal and as the goal
    /// being driven to. `Withdrawn { started: true }` when the robot was going there (or
    /// holding it), `{ started: false }` when it had the goal but had not started it.
    fn release_goal(&mut self, id: u32) -> GoalChange {
        let was_goal = self.goal.is_some_and(|(g, _)| g == id);
        if was_goal {
            self.goal = None;
            self.counters.goal_pending_global = 0;
        }
        if self.driving == Some(id) {
            self.driving = None;
            GoalChange::Withdrawn { started: true }
        } else if was_goal {
            GoalChange::Withdrawn { started: false }
        } else {
            GoalChange::None
        }
    }

    /// The live marks by id.
    pub fn live(&self) -> &BTreeMap<u32, MapMark> {
        &self.live
    }

    pub fn counters(&self) -> MarkCounters {
        self.counters
    }

    /// The goal mark whose go-to the robot is on or holding (status `goal_mark`).
    pub fn driving(&self) -> Option<u32> {
        self.driving
    }

    /// The id of the goal mark that is the robot's instruction, if any (started or not).
    pub fn goal(&self) -> Option<u32> {
        self.goal.map(|(id, _)| id)
    }

    /// The robot's goal when it is not started yet and can be placed now; updates
    /// [`MarkCounters::goal_pending_global`]. The node then calls [`Self::goal_started`]
    /// or [`Self::goal_refused`].
    pub fn goal_to_start(&mut self, global_from_local: Option<Pose2>) -> Option<GoalStart> {
        let (id, _) = self.goal.filter(|(_, started)| !started)?;
        let m = self.live.get(&id)?;
        let from_master = self
            .assigned_any
            .and_then(|(a, point)| (a == id).then_some(point).flatten());
        let Some(local_m) = place(m, Frame::Local, global_from_local).or(from_master) else {
            self.counters.goal_pending_global = 1;
            return None;
        };
        let global_m = (m.frame == Frame::Global).then(|| (f64::from(m.x_m), f64::from(m.y_m)));
        self.counters.goal_pending_global = 0;
        Some(GoalStart {
            id,
            local_m,
            global_m,
        })
    }

    /// The robot started going to goal `id` (from [`Self::goal_to_start`]).
    pub fn goal_started(&mut self, id: u32) {
        if self.goal == Some((id, false)) {
            self.goal = Some((id, true));
            self.driving = Some(id);
            self.counters.goals_started += 1;
        }
    }

    /// The command state refused the goal from [`Self::goal_to_start`]: dropped (a goal
    /// for any robot may be handed to it again once it can take it).
    pub fn goal_refused(&mut self) {
        if let Some((id, _)) = self.goal.take() {
            self.counters.goals_refused += 1;
            if self.assigned_any.is_some_and(|(a, _)| a == id) {
                self.assigned_any = None;
            }
        }
    }

    /// The current master's assignment: `mine` is the goal mark for any robot it handed
    /// to this robot (with the master's point for it in the local frame), `others` the
    /// goal marks it handed to other robots. What changed about this robot's goal (see
    /// the module docs): [`GoalChange::New`] when it takes `mine`, `Withdrawn` when the
    /// goal it had taken went to another robot.
    pub fn on_assigned_goals(
        &mut self,
        mine: Option<(u32, (f64, f64))>,
        others: &[u32],
    ) -> GoalChange {
        let mut change = GoalChange::None;
        if let Some((id, _)) = self.assigned_any
            && others.contains(&id)
        {
            self.assigned_any = None;
            self.counters.any_goals_handed_over += 1;
            change = self.release_goal(id);
            if change == (GoalChange::Withdrawn { started: true }) {
                tracing::debug!(id, "goal mark for any robot handed to another robot");
            }
        }
        let Some((id, point)) = mine else {
            return change;
        };
        if let Some((a, p)) = self.assigned_any.as_mut()
            && *a == id
        {
            *p = Some(point);
            return change;
        }
        let own_goal = self
            .goal
            .and_then(|(g, _)| self.live.get(&g))
            .is_some_and(|m| m.for_robot == Some(self.robot));
        let takeable = self.live.get(&id).is_some_and(Self::is_any_goal)
            && !self.declined_any.contains(&id)
            && !own_goal;
        if !takeable {
            return change;
        }
        self.assigned_any = Some((id, Some(point)));
        self.goal = Some((id, false));
        self.counters.goals_taken += 1;
        self.counters.any_goals_taken += 1;
        tracing::debug!(
            id,
            "goal mark for any robot handed to this robot: its goal now"
        );
        GoalChange::New
    }

    /// The goal mark for any robot this robot took from the master's split, if any.
    pub fn assigned_any(&self) -> Option<u32> {
        self.assigned_any.map(|(id, _)| id)
    }

    /// The live goal marks for no robot in particular, placed in the global frame (the
    /// master's task split); local-frame ones are placed with this robot's
    /// `global_from_local` and left out without it. Sorted by id.
    pub fn any_goals_global(&self, global_from_local: Option<Pose2>) -> Vec<(u32, (f64, f64))> {
        self.live
            .values()
            .filter(|m| Self::is_any_goal(m))
            .filter_map(|m| place(m, Frame::Global, global_from_local).map(|at| (m.id, at)))
            .collect()
    }

    /// The operator sent a command (the node's command state took it): the newest
    /// instruction wins, so the goal mark is no longer acted on, and a return home chooses
    /// its target again.
    pub fn on_operator_command(&mut self) {
        let goal = self.goal.take().map(|(id, _)| id);
        let driving = self.driving.take();
        if let Some(id) = goal.or(driving) {
            self.counters.goals_overridden += 1;
            self.counters.goal_pending_global = 0;
            tracing::debug!(id, "an operator command overrides the goal mark");
        }
        if let Some((id, _)) = self.assigned_any.take()
            && (goal == Some(id) || driving == Some(id))
        {
            // The master passes it on once it sees this robot not going.
            self.declined_any.insert(id);
            self.counters.any_goals_declined += 1;
        }
        self.return_choice = None;
    }

    /// The robot is not returning home (the next return chooses its target again).
    pub fn end_return(&mut self) {
        self.return_choice = None;
    }

    /// The target of the current return home, once chosen.
    pub fn return_target(&self) -> Option<ReturnTarget> {
        self.return_choice.as_ref().map(|c| c.target)
    }

    /// Where returning home goes, in the local frame, for a robot at `robot_m` (local
    /// frame): see the module docs. Updates [`MarkCounters::home_pending_global`].
    pub fn return_point_local(
        &mut self,
        robot_m: (f64, f64),
        global_from_local: Option<Pose2>,
    ) -> (f64, f64) {
        let mut home: Option<(u32, (f64, f64))> = None;
        let mut docks: Vec<(u32, (f64, f64))> = Vec::new();
        let mut pending = 0u64;
        for m in self.live.values().filter(|m| self.is_my_home_or_dock(m)) {
            let Some(at) = place(m, Frame::Local, global_from_local) else {
                pending += 1;
                continue;
            };
            match m.kind {
                // Ids ascend: the last placed is the newest.
                MarkKind::Home => home = Some((m.id, at)),
                _ => docks.push((m.id, at)),
            }
        }
        self.counters.home_pending_global = pending;
        let placed: Vec<u32> = home.iter().chain(&docks).map(|(id, _)| *id).collect();
        let point_of = |t: ReturnTarget| match t {
            ReturnTarget::Origin => Some((0.0, 0.0)),
            ReturnTarget::Home(id) => home.filter(|h| h.0 == id).map(|h| h.1),
            ReturnTarget::Dock(id) => docks.iter().find(|d| d.0 == id).map(|d| d.1),
        };
        if let Some(c) = &self.return_choice
            && c.generation == self.home_generation
            && c.placed == placed
            && let Some(at) = point_of(c.target)
        {
            return at;
        }
        let (home_target, home_m) = match home {
            Some((id, at)) => (ReturnTarget::Home(id), at),
            None => (ReturnTarget::Origin, (0.0, 0.0)),
        };
        let dist = |p: (f64, f64)| (p.0 - robot_m.0).hypot(p.1 - robot_m.1);
        let (mut target, mut at) = (home_target, home_m);
        for &(id, p) in &docks {
            if dist(p) < dist(at) {
                (target, at) = (ReturnTarget::Dock(id), p);
            }
        }
        if target == ReturnTarget::Origin {
            self.counters.returns_to_origin += 1;
        } else {
            self.counters.returns_to_marks += 1;
        }
        tracing::debug!(
            ?target,
            x_m = at.0,
            y_m = at.1,
            docks = docks.len(),
            pending,
            "return home: target chosen"
        );
        self.return_choice = Some(ReturnChoice {
            target,
            generation: self.home_generation,
            placed,
        });
        at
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
            let Some(at) = place(m, into, global_from_local) else {
                unplaced += 1;
                continue;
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
        let mut m = Marks::new(RobotId(1), MarkOptions::default());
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
        let mut m = Marks::new(RobotId(1), MarkOptions { max_marks: 2 });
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

    fn point(id: u32, kind: MarkKind, x_m: f32, y_m: f32, frame: Frame) -> MapMark {
        MapMark {
            id,
            kind,
            x_m,
            y_m,
            radius_m: 0.0,
            frame,
            for_robot: None,
            label: String::new(),
            removed: false,
        }
    }

    fn removal(mut m: MapMark) -> MapMark {
        m.removed = true;
        m
    }

    #[test]
    fn newest_placeable_home_and_the_nearest_of_home_and_docks() {
        let mut m = Marks::new(RobotId(1), MarkOptions::default());
        assert_eq!(m.return_point_local((5.0, 0.0), None), (0.0, 0.0));
        assert_eq!(m.return_target(), Some(ReturnTarget::Origin));
        m.on_mark(2, CONSOLE, point(2, MarkKind::Home, 1.0, 0.0, Frame::Local))
            .unwrap();
        m.on_mark(5, CONSOLE, point(5, MarkKind::Home, 3.0, 0.0, Frame::Local))
            .unwrap();
        // A newer home in the global frame cannot be placed yet: the newest placed one.
        m.on_mark(
            9,
            CONSOLE,
            point(9, MarkKind::Home, 8.0, 0.0, Frame::Global),
        )
        .unwrap();
        // Homes of other robots do not count.
        let mut theirs = point(11, MarkKind::Home, 5.0, 0.0, Frame::Local);
        theirs.for_robot = Some(RobotId(2));
        m.on_mark(11, CONSOLE, theirs).unwrap();
        assert_eq!(m.return_point_local((5.0, 0.0), None), (3.0, 0.0));
        assert_eq!(m.return_target(), Some(ReturnTarget::Home(5)));
        assert_eq!(m.counters().home_pending_global, 1);
        // Placed (local frame 1 m along x in the global one): (8, 0) global is (7, 0).
        let g = Some(Pose2::new(1.0, 0.0, 0.0));
        let at = m.return_point_local((5.0, 0.0), g);
        assert!((at.0 - 7.0).abs() < 1e-9 && at.1.abs() < 1e-9, "{at:?}");
        assert_eq!(m.return_target(), Some(ReturnTarget::Home(9)));
        // Docks: the nearest of home and docks from where the robot stands, kept while it
        // drives (the robot moving does not change the choice) ...
        m.on_mark(
            12,
            CONSOLE,
            point(12, MarkKind::Dock, 5.0, 1.0, Frame::Local),
        )
        .unwrap();
        m.on_mark(
            13,
            CONSOLE,
            point(13, MarkKind::Dock, 5.0, -3.0, Frame::Local),
        )
        .unwrap();
        assert_eq!(m.return_point_local((5.0, 0.0), g), (5.0, 1.0));
        assert_eq!(m.return_target(), Some(ReturnTarget::Dock(12)));
        assert_eq!(m.return_point_local((5.0, -2.5), g), (5.0, 1.0));
        // ... and made again when a dock goes, or the return starts again.
        m.on_mark(
            12,
            CONSOLE,
            removal(point(12, MarkKind::Dock, 5.0, 1.0, Frame::Local)),
        )
        .unwrap();
        assert_eq!(m.return_point_local((5.0, -2.5), g), (5.0, -3.0));
        m.end_return();
        let at = m.return_point_local((7.0, 0.5), g);
        assert!((at.0 - 7.0).abs() < 1e-9, "{at:?}");
        let c = m.counters();
        assert_eq!((c.returns_to_origin, c.returns_to_marks), (1, 5));
    }

    #[test]
    fn a_goal_for_this_robot_is_taken_once_per_place_and_withdrawn_on_removal() {
        let mut m = Marks::new(RobotId(1), MarkOptions::default());
        let mut goal = point(4, MarkKind::Goal, 2.0, 1.0, Frame::Global);
        // For nobody, or for another robot: held, not taken.
        assert_eq!(m.on_mark(4, CONSOLE, goal.clone()), Ok(GoalChange::None));
        assert_eq!(m.counters().goals_unassigned, 1);
        goal.for_robot = Some(RobotId(2));
        assert_eq!(m.on_mark(4, CONSOLE, goal.clone()), Ok(GoalChange::None));
        assert_eq!(m.counters().goals_unassigned, 0);
        // For us: taken; pending until it can be placed.
        goal.for_robot = Some(RobotId(1));
        assert_eq!(m.on_mark(4, CONSOLE, goal.clone()), Ok(GoalChange::New));
        assert_eq!(m.goal_to_start(None), None);
        assert_eq!(m.counters().goal_pending_global, 1);
        let g = Some(Pose2::new(1.0, 0.0, 0.0));
        let start = m.goal_to_start(g).unwrap();
        assert_eq!(start.global_m, Some((2.0, 1.0)));
        assert!((start.local_m.0 - 1.0).abs() < 1e-9 && (start.local_m.1 - 1.0).abs() < 1e-9);
        m.goal_started(4);
        assert_eq!(m.goal_to_start(g), None, "started once");
        // The console's republication is no new instruction; a new label neither.
        goal.label = "rubble".into();
        assert_eq!(m.on_mark(4, CONSOLE, goal.clone()), Ok(GoalChange::None));
        // Moved: a new instruction. Removed while it is ours: withdrawn.
        goal.x_m = 3.0;
        assert_eq!(m.on_mark(4, CONSOLE, goal.clone()), Ok(GoalChange::New));
        m.goal_started(4);
        assert_eq!(
            m.on_mark(4, CONSOLE, removal(goal.clone())),
            Ok(GoalChange::Withdrawn { started: true })
        );
        // An operator command takes over: the removal afterwards changes nothing.
        assert_eq!(m.on_mark(4, CONSOLE, goal.clone()), Ok(GoalChange::New));
        m.on_operator_command();
        assert_eq!(m.goal(), None);
        assert_eq!(m.on_mark(4, CONSOLE, removal(goal)), Ok(GoalChange::None));
        let c = m.counters();
        assert_eq!(
            (
                c.goals_taken,
                c.goals_started,
                c.goals_withdrawn,
                c.goals_overridden
            ),
            (3, 2, 1, 1)
        );
    }

    #[test]
    fn a_goal_for_any_robot_is_taken_when_the_master_hands_it_over() {
        let mut m = Marks::new(RobotId(1), MarkOptions::default());
        let any = point(4, MarkKind::Goal, 2.0, 1.0, Frame::Global);
        assert_eq!(m.on_mark(4, CONSOLE, any.clone()), Ok(GoalChange::None));
        assert_eq!(m.goal(), None, "held, nobody handed it to us");
        // A mark we do not hold, or handed to another robot: nothing.
        assert_eq!(
            m.on_assigned_goals(Some((9, (0.0, 0.0))), &[]),
            GoalChange::None
        );
        assert_eq!(m.on_assigned_goals(None, &[4]), GoalChange::None);
        // Handed to us: our goal, at the master's point while we cannot place it.
        assert_eq!(
            m.on_assigned_goals(Some((4, (1.5, 0.5))), &[]),
            GoalChange::New
        );
        assert_eq!((m.goal(), m.assigned_any()), (Some(4), Some(4)));
        let start = m.goal_to_start(None).unwrap();
        assert_eq!(
            (start.local_m, start.global_m),
            ((1.5, 0.5), Some((2.0, 1.0)))
        );
        // Our own placement wins once we have one.
        let g = Some(Pose2::new(1.0, 0.0, 0.0));
        assert_eq!(m.goal_to_start(g).unwrap().local_m, (1.0, 1.0));
        m.goal_started(4);
        // Every later round repeats it: nothing new; the republished mark neither.
        assert_eq!(
            m.on_assigned_goals(Some((4, (1.5, 0.5))), &[]),
            GoalChange::None
        );
        assert_eq!(m.on_mark(4, CONSOLE, any.clone()), Ok(GoalChange::None));
        // Moved: a new instruction for its taker (the master's old point forgotten).
        let mut moved = any.clone();
        moved.x_m = 3.0;
        assert_eq!(m.on_mark(4, CONSOLE, moved.clone()), Ok(GoalChange::New));
        assert_eq!(m.goal_to_start(None), None, "waits to be placed");
        assert_eq!(m.goal_to_start(g).unwrap().local_m, (2.0, 1.0));
        m.goal_started(4);
        // The master hands it to another robot: let go, back to exploring.
        assert_eq!(
            m.on_assigned_goals(None, &[4]),
            GoalChange::Withdrawn { started: true }
        );
        assert_eq!((m.goal(), m.assigned_any()), (None, None));
        // Handed back, then removed: withdrawn like a goal named for us.
        assert_eq!(
            m.on_assigned_goals(Some((4, (2.0, 1.0))), &[]),
            GoalChange::New
        );
        m.goal_started(4);
        assert_eq!(
            m.on_mark(4, CONSOLE, removal(moved.clone())),
            Ok(GoalChange::Withdrawn { started: true })
        );
        assert_eq!(m.assigned_any(), None);
        // An operator command takes us off it: declined until the mark moves.
        assert_eq!(m.on_mark(4, CONSOLE, moved.clone()), Ok(GoalChange::None));
        assert_eq!(
            m.on_assigned_goals(Some((4, (2.0, 1.0))), &[]),
            GoalChange::New
        );
        m.goal_started(4);
        m.on_operator_command();
        assert_eq!(
            m.on_assigned_goals(Some((4, (2.0, 1.0))), &[]),
            GoalChange::None,
            "declined"
        );
        assert_eq!(m.on_mark(4, CONSOLE, any.clone()), Ok(GoalChange::None));
        assert_eq!(
            m.on_assigned_goals(Some((4, (1.0, 1.0))), &[]),
            GoalChange::New,
            "moved: taken again"
        );
        // Our own goal mark outranks it, and then no goal for any robot is taken.
        let mut own = point(6, MarkKind::Goal, 0.5, 0.5, Frame::Local);
        own.for_robot = Some(RobotId(1));
        assert_eq!(m.on_mark(6, CONSOLE, own), Ok(GoalChange::New));
        assert_eq!((m.goal(), m.assigned_any()), (Some(6), None));
        let other = point(7, MarkKind::Goal, 5.0, 5.0, Frame::Local);
        m.on_mark(7, CONSOLE, other).unwrap();
        assert_eq!(
            m.on_assigned_goals(Some((7, (5.0, 5.0))), &[]),
            GoalChange::None
        );
        assert_eq!(
            m.any_goals_global(None),
            vec![(4, (2.0, 1.0))],
            "the local-frame one waits for a placement"
        );
        assert_eq!(
            m.any_goals_global(Some(Pose2::new(1.0, 0.0, 0.0))),
            vec![(4, (2.0, 1.0)), (7, (6.0, 5.0))]
        );
        let c = m.counters();
        assert_eq!(
            (
                c.any_goals_taken,
                c.any_goals_handed_over,
                c.any_goals_declined,
                c.goals_unassigned
            ),
            (4, 1, 1, 2)
        );
    }

    #[test]
    fn a_newer_goal_waiting_to_be_placed_and_the_older_one_removed() {
        let mut m = Marks::new(RobotId(1), MarkOptions::default());
        let mut a = point(1, MarkKind::Goal, 1.0, 0.0, Frame::Local);
        a.for_robot = Some(RobotId(1));
        let mut b = point(2, MarkKind::Goal, 5.0, 0.0, Frame::Global);
        b.for_robot = Some(RobotId(1));
        assert_eq!(m.on_mark(1, CONSOLE, a.clone()), Ok(GoalChange::New));
        let start = m.goal_to_start(None).unwrap();
        assert_eq!(
            (start.id, start.local_m, start.global_m),
            (1, (1.0, 0.0), None)
        );
        m.goal_started(1);
        // The newer goal is the instruction but cannot be placed: the robot goes on to the
        // older one, and removing that one sends it exploring until the newer is placed.
        assert_eq!(m.on_mark(2, CONSOLE, b.clone()), Ok(GoalChange::New));
        assert_eq!(m.goal_to_start(None), None);
        assert_eq!(m.goal(), Some(2));
        assert_eq!(
            m.on_mark(1, CONSOLE, removal(a)),
            Ok(GoalChange::Withdrawn { started: true })
        );
        assert_eq!(m.counters().goal_pending_global, 1);
        // Removed before it could be placed: withdrawn, nothing was started.
        assert_eq!(
            m.on_mark(2, CONSOLE, removal(b)),
            Ok(GoalChange::Withdrawn { started: false })
        );
        assert_eq!(m.goal(), None);
        let c = m.counters();
        assert_eq!(
            (c.goals_taken, c.goals_started, c.goals_withdrawn),
            (2, 1, 1)
        );
        assert_eq!(c.goal_pending_global, 0);
    }
}
