//! Right of way between robots that meet where they cannot pass (docs/exploration.md
//! "Robots that meet"). Each robot's planner sees another robot only as an obstacle in
//! its laser map, so two robots that meet head-on in a passage one body wide both find
//! their way closed and stop, nose to nose, for good. The mesh tells them more: where the
//! other robots are (their pose estimates, placed through the master's `global_from_local`
//! of both robots) and whether they drive on their own (status mode).
//!
//! The rule: of two robots driving on their own, the one with the lower id has the right
//! of way. A robot gives way when another robot with the right of way, moving (it moved
//! [`RightOfWayOptions::moving_m`] within [`RightOfWayOptions::moving_window_ns`]), comes
//! closer than [`RightOfWayOptions::meet_radius_m`] in front of it (within ±90° of its
//! heading): it backs along its own trail (the way it came, known free) for
//! [`RightOfWayOptions::retreat_m`], then holds until that robot is
//! [`RightOfWayOptions::clear_radius_m`] away, stopped, gone, or
//! [`RightOfWayOptions::hold_ns`] passed; if the robot comes close in front again it backs
//! further; it stops giving way at once when it no longer sees that robot (cut off,
//! unplaced). The robot with the right of way does nothing special: its laser sees the way
//! open once the other has backed off, and its next plan goes through. A robot that is
//! stopped, paused or driven by hand is an obstacle, not a robot to give way to (it will
//! not move); robots not placed in the global frame yet, or cut off, are not seen here
//! (the stand-off can still happen then).
//!
//! Pure: positions and times come from the caller (the node, `node::mod`), in the
//! robot's local frame.

use std::collections::{BTreeMap, VecDeque};

use meshslam_slam::Pose2;
use meshslam_wire::RobotId;

/// When and how far to give way.
#[derive(Debug, Clone, PartialEq)]
pub struct RightOfWayOptions {
    /// Give way at all (false: robots that meet where they cannot pass stop there).
    pub enabled: bool,
    /// A robot with the right of way closer than this (centre to centre) in front is met.
    /// Below the 0.9 m between robots that start abreast.
    pub meet_radius_m: f64,
    /// How far the robot backs along its trail each time it gives way.
    pub retreat_m: f64,
    /// It holds until the other robot is this far away ...
    pub clear_radius_m: f64,
    /// ... or this long at most.
    pub hold_ns: u64,
    /// A robot is moving if it went this far within `moving_window_ns`.
    pub moving_m: f64,
    pub moving_window_ns: u64,
    /// Trail points are this far apart; the trail keeps at most `trail_length_m` of them.
    pub trail_spacing_m: f64,
    pub trail_length_m: f64,
}

impl Default for RightOfWayOptions {
    fn default() -> Self {
        Self {
            enabled: true,
            meet_radius_m: 0.8,
            retreat_m: 3.0,
            clear_radius_m: 1.5,
            hold_ns: 20_000_000_000,
            moving_m: 0.1,
            moving_window_ns: 2_000_000_000,
            trail_spacing_m: 0.2,
            trail_length_m: 40.0,
        }
    }
}

/// Another robot as the node sees it now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OtherRobot {
    pub robot: RobotId,
    /// Its position in this robot's local frame.
    pub local_m: (f64, f64),
    /// It drives on its own (status `Exploring`, `GoingTo`, `ReturningHome`): it could
    /// give way too.
    pub autonomous: bool,
}

/// Where each other robot was when it last moved (to tell moving from stopped).
#[derive(Debug, Default)]
struct Motion {
    /// Robot → time of its last move of `moving_m` (None: not since first seen), and
    /// where it was then.
    last_move: BTreeMap<RobotId, (Option<u64>, (f64, f64))>,
}

impl Motion {
    fn observe(&mut self, now_ns: u64, others: &[OtherRobot], moving_m: f64) {
        for o in others {
            let entry = self.last_move.entry(o.robot).or_insert((None, o.local_m));
            if dist(entry.1, o.local_m) >= moving_m {
                *entry = (Some(now_ns), o.local_m);
            }
        }
    }

    /// Whether `robot` moved within `window_ns` before `now_ns`.
    fn moving(&self, robot: RobotId, now_ns: u64, window_ns: u64) -> bool {
        self.last_move
            .get(&robot)
            .and_then(|(t, _)| *t)
            .is_some_and(|t| now_ns.saturating_sub(t) <= window_ns)
    }
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// The way the robot came: its positions, oldest first, `trail_spacing_m` apart.
#[derive(Debug, Default)]
pub struct Trail {
    points: VecDeque<(f64, f64)>,
}

impl Trail {
    /// Records where the robot is (a point when it moved `spacing_m` from the last one).
    pub fn record(&mut self, at_m: (f64, f64), spacing_m: f64, max_points: usize) {
        if self
            .points
            .back()
            .is_none_or(|p| dist(*p, at_m) >= spacing_m)
        {
            self.points.push_back(at_m);
            while self.points.len() > max_points.max(1) {
                self.points.pop_front();
            }
        }
    }

    /// A path back along the trail from `from_m` for about `length_m` (starting at the
    /// trail point nearest `from_m`); the trail is cut there (the points ahead of it are
    /// the way the robot is leaving). Empty when the trail has nothing behind the robot.
    pub fn back_path(&mut self, from_m: (f64, f64), length_m: f64) -> Vec<(f64, f64)> {
        let Some(nearest) = (0..self.points.len())
            .min_by(|&a, &b| dist(self.points[a], from_m).total_cmp(&dist(self.points[b], from_m)))
        else {
            return Vec::new();
        };
        self.points.truncate(nearest + 1);
        let mut path = vec![from_m];
        let mut length = 0.0;
        for i in (0..=nearest).rev() {
            let p = self.points[i];
            length += dist(*path.last().unwrap_or(&from_m), p);
            path.push(p);
            if length >= length_m {
                break;
            }
        }
        if path.len() < 2 || length < 1e-6 {
            return Vec::new();
        }
        path
    }
}

/// What the robot should do about the others.
#[derive(Debug, Clone, PartialEq)]
pub enum Way {
    /// Nobody to give way to.
    Go,
    /// Give way to `to`: back along this path (local frame; empty = no trail, stop).
    GiveWay {
        to: RobotId,
        back_m: Vec<(f64, f64)>,
    },
}

/// See the module docs.
#[derive(Debug)]
pub struct RightOfWay {
    options: RightOfWayOptions,
    me: RobotId,
    trail: Trail,
    motion: Motion,
}

impl RightOfWay {
    pub fn new(me: RobotId, options: RightOfWayOptions) -> Self {
        Self {
            options,
            me,
            trail: Trail::default(),
            motion: Motion::default(),
        }
    }

    pub fn options(&self) -> &RightOfWayOptions {
        &self.options
    }

    /// Whether `other` has the right of way over this robot.
    pub fn yields_to(&self, other: &OtherRobot) -> bool {
        other.autonomous && other.robot < self.me
    }

    /// Called every autonomous tick with the robot's pose and the others: records the
    /// trail (unless `giving_way`: the robot is backing along it) and whether the others
    /// move. Then, unless already giving way, whether to give way now.
    pub fn update(
        &mut self,
        now_ns: u64,
        pose: &Pose2,
        others: &[OtherRobot],
        giving_way: bool,
    ) -> Way {
        let o = &self.options;
        self.motion.observe(now_ns, others, o.moving_m);
        let here = (pose.x_m, pose.y_m);
        if !giving_way {
            let max_points = (o.trail_length_m / o.trail_spacing_m).ceil() as usize;
            self.trail.record(here, o.trail_spacing_m, max_points);
        }
        if !o.enabled {
            return Way::Go;
        }
        match self.met(now_ns, pose, others) {
            Some(to) => Way::GiveWay {
                to,
                back_m: self.trail.back_path(here, self.options.retreat_m),
            },
            None => Way::Go,
        }
    }

    /// The robot with the right of way, moving, closer than `meet_radius_m` in front.
    fn met(&self, now_ns: u64, pose: &Pose2, others: &[OtherRobot]) -> Option<RobotId> {
        let o = &self.options;
        let (s, c) = pose.theta_rad.sin_cos();
        others
            .iter()
            .filter(|r| self.yields_to(r))
            .filter(|r| self.motion.moving(r.robot, now_ns, o.moving_window_ns))
            .filter(|r| {
                let (dx, dy) = (r.local_m.0 - pose.x_m, r.local_m.1 - pose.y_m);
                dx.hypot(dy) < o.meet_radius_m && dx * c + dy * s > 0.0
            })
            .map(|r| r.robot)
            .min()
    }

    /// Whether the robot given way to is out of the way at `now_ns`: this far, stopped,
    /// or not seen.
    pub fn clear_of(&self, to: RobotId, now_ns: u64, pose: &Pose2, others: &[OtherRobot]) -> bool {
        let o = &self.options;
        others.iter().find(|r| r.robot == to).is_none_or(|r| {
            dist(r.local_m, (pose.x_m, pose.y_m)) >= o.clear_radius_m
                || !self.motion.moving(to, now_ns, o.moving_window_ns)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn other(robot: u16, x_m: f64, y_m: f64) -> OtherRobot {
        OtherRobot {
            robot: RobotId(robot),
            local_m: (x_m, y_m),
            autonomous: true,
        }
    }

    /// Robot `me` driving along +x from the origin to `to_x_m` (0.1 m a tick), recording
    /// its trail, with nobody around.
    fn driven(me: u16, to_x_m: f64) -> (RightOfWay, u64) {
        let mut row = RightOfWay::new(RobotId(me), RightOfWayOptions::default());
        let mut t = 0;
        for i in 0..=(to_x_m * 10.0).round() as i32 {
            let x = f64::from(i) * 0.1;
            assert_eq!(row.update(t, &Pose2::new(x, 0.0, 0.0), &[], false), Way::Go);
            t += S / 10;
        }
        (row, t)
    }

    #[test]
    fn the_higher_id_backs_along_its_trail_when_a_lower_id_comes_close_in_front() {
        let (mut row, t) = driven(2, 5.0);
        let pose = Pose2::new(5.0, 0.0, 0.0);
        // Robot 1 coming toward it along the corridor: far, then within 0.8 m.
        assert_eq!(row.update(t, &pose, &[other(1, 6.5, 0.0)], false), Way::Go);
        let way = row.update(t + S / 10, &pose, &[other(1, 5.7, 0.0)], false);
        let Way::GiveWay { to, back_m } = way else {
            panic!("{way:?}");
        };
        assert_eq!(to, RobotId(1));
        // Back the way it came: from where it stands toward x = 2, about 3 m.
        assert_eq!(back_m[0], (5.0, 0.0));
        let end = *back_m.last().unwrap();
        assert!(
            (end.0 - 2.0).abs() < 0.35 && end.1.abs() < 1e-9,
            "{back_m:?}"
        );
        assert!(back_m.windows(2).all(|w| w[1].0 < w[0].0), "{back_m:?}");
        // Not out of the way while robot 1 moves close by; out once it is far or stopped.
        let pose = Pose2::new(2.0, 0.0, 0.0);
        assert!(!row.clear_of(RobotId(1), t + S, &pose, &[other(1, 3.0, 0.0)]));
        assert!(row.clear_of(RobotId(1), t + S, &pose, &[other(1, 4.0, 0.0)]));
        assert!(row.clear_of(RobotId(1), t + 4 * S, &pose, &[other(1, 3.0, 0.0)]));
        assert!(row.clear_of(RobotId(1), t + S, &pose, &[]));
    }

    #[test]
    fn nobody_gives_way_to_a_robot_behind_stopped_not_driving_or_of_higher_id() {
        let (mut row, t) = driven(2, 5.0);
        let pose = Pose2::new(5.0, 0.0, 0.0);
        // Moving, close, but behind; moving, close, in front, but a higher id (it is the one
        // to give way); close in front but paused or driven by hand (an obstacle).
        let paused = |x_m| OtherRobot {
            autonomous: false,
            ..other(4, x_m, 0.0)
        };
        let first = [other(1, 3.5, 0.0), other(3, 6.5, 0.0), paused(6.5)];
        assert_eq!(row.update(t, &pose, &first, false), Way::Go);
        let then = [other(1, 4.5, 0.0), other(3, 5.5, 0.0), paused(5.5)];
        assert_eq!(row.update(t + S / 10, &pose, &then, false), Way::Go);
        // Standing in front: an obstacle until it moves.
        let mut row = RightOfWay::new(RobotId(2), RightOfWayOptions::default());
        for i in 0..40 {
            let way = row.update(i * S / 10, &pose, &[other(1, 5.6, 0.0)], false);
            assert_eq!(way, Way::Go);
        }
        assert_eq!(
            row.update(41 * S / 10, &pose, &[other(1, 5.4, 0.0)], false),
            Way::GiveWay {
                to: RobotId(1),
                back_m: Vec::new()
            },
            "it moved: give way (no trail behind: just stop)"
        );
        // Off.
        let mut off = RightOfWay::new(
            RobotId(2),
            RightOfWayOptions {
                enabled: false,
                ..RightOfWayOptions::default()
            },
        );
        assert_eq!(off.update(0, &pose, &[other(1, 5.5, 0.0)], false), Way::Go);
    }

    #[test]
    fn backing_twice_goes_on_along_the_trail_not_back_to_where_it_was() {
        let (mut row, t) = driven(2, 8.0);
        let pose = Pose2::new(8.0, 0.0, 0.0);
        assert_eq!(row.update(t, &pose, &[other(1, 9.0, 0.0)], false), Way::Go);
        let first = row.update(t + S / 10, &pose, &[other(1, 8.6, 0.0)], false);
        let Way::GiveWay { back_m, .. } = first else {
            panic!("{first:?}");
        };
        let end = *back_m.last().unwrap();
        // Backed to x ≈ 5 (no trail recorded while giving way), met again there.
        let pose = Pose2::new(end.0, 0.0, 0.0);
        assert_eq!(
            row.update(t + S, &pose, &[other(1, 6.0, 0.0)], true),
            Way::Go,
            "1 m away: not met"
        );
        let again = row.update(t + 2 * S, &pose, &[other(1, end.0 + 0.6, 0.0)], true);
        let Way::GiveWay { back_m, .. } = again else {
            panic!("{again:?}");
        };
        let end2 = *back_m.last().unwrap();
        assert!(
            (end2.0 - (end.0 - 3.0)).abs() < 0.35,
            "{end:?} then {back_m:?}"
        );
    }
}
