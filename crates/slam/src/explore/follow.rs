//! Path following for a differential drive: pure pursuit (Coulter 1992) with velocity,
//! turn-rate and acceleration limits, turning in place when the path is far off the
//! heading, and slowing down on curves and towards the goal.
//!
//! Corners: pure pursuit steers at a point `lookahead_m` ahead on the path, so at a
//! waypoint where the path turns it starts turning early and cuts the inside of the
//! corner, by about 0.41 · lookahead at a right angle (the arc tangent to both legs at
//! the lookahead distance) — and the inside of a corner is where the wall is (a door
//! jamb, the end of a partition). So the lookahead stops at a waypoint where the path
//! turns by more than `corner_angle_rad` until the robot is within `corner_tolerance_m`
//! of it: the robot drives to the corner, slowing to `corner_speed_mps`, and turns there
//! (in place when the next leg is more than `rotate_in_place_rad` off its heading).

use super::{ExploreError, positive};
use crate::pose::{Pose2, normalize_angle};
use serde::{Deserialize, Serialize};

/// Controller limits and gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PurePursuitOptions {
    /// Distance along the path to the point the robot steers towards.
    pub lookahead_m: f64,
    pub max_speed_mps: f64,
    pub max_turn_rate_rps: f64,
    /// Bound on |Δv| per second (forward acceleration and braking).
    pub max_accel_mps2: f64,
    /// Arrived when the robot is this close to the last waypoint.
    pub goal_tolerance_m: f64,
    /// Turn in place (v = 0) while the lookahead point is more than this off the heading.
    pub rotate_in_place_rad: f64,
    /// Speed is at most `approach_gain · distance to goal` (a linear ramp to the goal).
    pub approach_gain_per_s: f64,
    /// A waypoint where the path turns by more than this is a corner: the lookahead does
    /// not reach past it until the robot is within `corner_tolerance_m` of it (see the
    /// module docs). `PI` or more: no corners (plain pure pursuit).
    pub corner_angle_rad: f64,
    pub corner_tolerance_m: f64,
    /// Towards a corner the speed is at most `corner_speed_mps + approach_gain ·
    /// distance to the corner`.
    pub corner_speed_mps: f64,
}

impl Default for PurePursuitOptions {
    fn default() -> Self {
        Self {
            lookahead_m: 0.5,
            max_speed_mps: 0.5,
            max_turn_rate_rps: 1.2,
            max_accel_mps2: 1.0,
            goal_tolerance_m: 0.15,
            rotate_in_place_rad: 0.9,
            approach_gain_per_s: 1.0,
            corner_angle_rad: 0.6,
            corner_tolerance_m: 0.05,
            corner_speed_mps: 0.1,
        }
    }
}

impl PurePursuitOptions {
    pub fn validate(&self) -> Result<(), ExploreError> {
        positive("lookahead_m", self.lookahead_m)?;
        positive("max_speed_mps", self.max_speed_mps)?;
        positive("max_turn_rate_rps", self.max_turn_rate_rps)?;
        positive("max_accel_mps2", self.max_accel_mps2)?;
        positive("goal_tolerance_m", self.goal_tolerance_m)?;
        positive("rotate_in_place_rad", self.rotate_in_place_rad)?;
        positive("approach_gain_per_s", self.approach_gain_per_s)?;
        positive("corner_angle_rad", self.corner_angle_rad)?;
        positive("corner_tolerance_m", self.corner_tolerance_m)?;
        positive("corner_speed_mps", self.corner_speed_mps)?;
        Ok(())
    }
}

/// Where the follower is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FollowStatus {
    Following,
    /// Within the goal tolerance of the last waypoint: the command is a stop.
    Arrived,
}

/// One velocity command for the differential drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowCommand {
    pub linear_mps: f64,
    pub angular_rps: f64,
    pub status: FollowStatus,
}

/// A pure-pursuit follower of one path (waypoints in metres, the frame of the robot pose
/// it is given). It remembers its progress along the path so it never steers back to a
/// part already passed, and its last speed for the acceleration limit.
#[derive(Debug, Clone)]
pub struct PathFollower {
    path: Vec<(f64, f64)>,
    options: PurePursuitOptions,
    /// Index of the segment the robot was last projected on.
    segment: usize,
    last_speed_mps: f64,
    /// Turning in place: goes on until the target is within a third of
    /// `rotate_in_place_rad` of the heading (hysteresis: a robot that stopped turning at
    /// the threshold would drive off 50° askew and swing wide of the next leg).
    turning: bool,
}

impl PathFollower {
    /// A follower for `path` (at least one waypoint).
    pub fn new(path: Vec<(f64, f64)>, options: &PurePursuitOptions) -> Result<Self, ExploreError> {
        options.validate()?;
        if path.is_empty() || path.iter().any(|p| !p.0.is_finite() || !p.1.is_finite()) {
            return Err(ExploreError::InvalidParameter {
                name: "path",
                reason: "needs at least one waypoint, all finite".into(),
            });
        }
        Ok(Self {
            path,
            options: options.clone(),
            segment: 0,
            last_speed_mps: 0.0,
            turning: false,
        })
    }

    /// Follows a new path (a re-plan) from its start, keeping the current speed so the
    /// acceleration limit carries over instead of restarting from standstill.
    pub fn set_path(&mut self, path: Vec<(f64, f64)>) -> Result<(), ExploreError> {
        let speed = self.last_speed_mps;
        *self = Self::new(path, &self.options)?;
        self.last_speed_mps = speed;
        Ok(())
    }

    #[must_use]
    pub fn path(&self) -> &[(f64, f64)] {
        &self.path
    }

    /// Distance still to drive along the path from the robot's projection (metres).
    #[must_use]
    pub fn remaining_m(&self, world_from_robot: &Pose2) -> f64 {
        let (seg, t) = self.project(world_from_robot);
        let a = self.path[seg];
        let mut rem = 0.0;
        if seg + 1 < self.path.len() {
            let b = self.path[seg + 1];
            rem += (1.0 - t) * (b.0 - a.0).hypot(b.1 - a.1);
            for w in self.path[seg + 1..].windows(2) {
                rem += (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
            }
        }
        rem
    }

    /// The command for the current pose; `dt_s` is the time until the next command (for
    /// the acceleration limit).
    pub fn command(&mut self, world_from_robot: &Pose2, dt_s: f64) -> FollowCommand {
        let o = &self.options;
        let Some(&goal) = self.path.last() else {
            return self.stop();
        };
        let to_goal_m = (goal.0 - world_from_robot.x_m).hypot(goal.1 - world_from_robot.y_m);
        let (seg, t) = self.project(world_from_robot);
        self.segment = seg;
        let at_end = seg + 2 >= self.path.len();
        if to_goal_m <= o.goal_tolerance_m && at_end {
            return self.stop();
        }
        let (target, corner_m) = self.lookahead_point(world_from_robot, seg, t);
        let (lx, ly) = world_from_robot
            .inverse()
            .transform_point(target.0, target.1);
        let bearing = ly.atan2(lx);
        let dt_s = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        let max_dv = o.max_accel_mps2 * dt_s;
        let turn_above = if self.turning {
            o.rotate_in_place_rad / 3.0
        } else {
            o.rotate_in_place_rad
        };
        self.turning = bearing.abs() > turn_above;
        if self.turning {
            // Brake first, then turn.
            let v = (self.last_speed_mps - max_dv).max(0.0);
            self.last_speed_mps = v;
            return FollowCommand {
                linear_mps: v,
                angular_rps: o.max_turn_rate_rps.copysign(bearing),
                status: FollowStatus::Following,
            };
        }
        let d2 = lx * lx + ly * ly;
        let curvature = if d2 > 1e-12 { 2.0 * ly / d2 } else { 0.0 };
        let mut v = o.max_speed_mps.min(o.approach_gain_per_s * to_goal_m);
        if let Some(d) = corner_m {
            v = v.min(o.corner_speed_mps + o.approach_gain_per_s * d);
        }
        if curvature.abs() > 1e-9 {
            v = v.min(o.max_turn_rate_rps / curvature.abs());
        }
        v = v
            .clamp(self.last_speed_mps - max_dv, self.last_speed_mps + max_dv)
            .max(0.0);
        self.last_speed_mps = v;
        let omega = (curvature * v).clamp(-o.max_turn_rate_rps, o.max_turn_rate_rps);
        // Nearly stopped but not aligned: keep turning towards the target.
        let omega = if v < 1e-3 && bearing.abs() > 1e-3 {
            (2.0 * bearing).clamp(-o.max_turn_rate_rps, o.max_turn_rate_rps)
        } else {
            omega
        };
        FollowCommand {
            linear_mps: v,
            angular_rps: omega,
            status: FollowStatus::Following,
        }
    }

    fn stop(&mut self) -> FollowCommand {
        self.last_speed_mps = 0.0;
        FollowCommand {
            linear_mps: 0.0,
            angular_rps: 0.0,
            status: FollowStatus::Arrived,
        }
    }

    /// Nearest point of the path to the robot, searched from the current segment onwards
    /// within a few lookahead distances (progress only moves forward): (segment, t ∈ [0, 1]).
    fn project(&self, pose: &Pose2) -> (usize, f64) {
        if self.path.len() < 2 {
            return (0, 0.0);
        }
        let p = (pose.x_m, pose.y_m);
        let horizon_m = 3.0 * self.options.lookahead_m + pose_distance(p, self.path[self.segment]);
        let mut best = (self.segment, 0.0, f64::INFINITY);
        let mut walked = 0.0;
        for s in self.segment..self.path.len() - 1 {
            let (a, b) = (self.path[s], self.path[s + 1]);
            let (ex, ey) = (b.0 - a.0, b.1 - a.1);
            let len2 = ex * ex + ey * ey;
            let t = if len2 > 0.0 {
                (((p.0 - a.0) * ex + (p.1 - a.1) * ey) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let q = (a.0 + t * ex, a.1 + t * ey);
            let d = pose_distance(p, q);
            if d < best.2 {
                best = (s, t, d);
            }
            walked += len2.sqrt();
            if walked > horizon_m {
                break;
            }
        }
        (best.0, best.1)
    }

    /// The point `lookahead_m` further along the path than (segment, t); the last waypoint
    /// when the path ends sooner; a corner waypoint (see the module docs) when it comes
    /// sooner and the robot is not within `corner_tolerance_m` of it, with the distance
    /// from the robot to that corner.
    fn lookahead_point(&self, pose: &Pose2, seg: usize, t: f64) -> ((f64, f64), Option<f64>) {
        let o = &self.options;
        let mut left = o.lookahead_m;
        let mut s = seg;
        let mut t = t;
        while s + 1 < self.path.len() {
            let (a, b) = (self.path[s], self.path[s + 1]);
            let len = pose_distance(a, b);
            let rest = (1.0 - t) * len;
            if rest >= left && len > 0.0 {
                let tt = t + left / len;
                return ((a.0 + tt * (b.0 - a.0), a.1 + tt * (b.1 - a.1)), None);
            }
            if s + 2 < self.path.len() && len > 0.0 {
                let c = self.path[s + 2];
                let turn =
                    normalize_angle((c.1 - b.1).atan2(c.0 - b.0) - (b.1 - a.1).atan2(b.0 - a.0));
                let to_corner_m = pose_distance((pose.x_m, pose.y_m), b);
                if turn.abs() > o.corner_angle_rad && to_corner_m > o.corner_tolerance_m {
                    return (b, Some(to_corner_m));
                }
            }
            left -= rest;
            s += 1;
            t = 0.0;
        }
        (self.path[self.path.len() - 1], None)
    }
}

fn pose_distance(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// Integrates a unicycle for `dt_s` (exact arc), for tests and simple simulations.
#[must_use]
pub fn integrate_unicycle(pose: &Pose2, linear_mps: f64, angular_rps: f64, dt_s: f64) -> Pose2 {
    let dtheta = angular_rps * dt_s;
    let (dx, dy) = if dtheta.abs() < 1e-9 {
        (linear_mps * dt_s, 0.0)
    } else {
        let r = linear_mps / angular_rps;
        (r * dtheta.sin(), r * (1.0 - dtheta.cos()))
    };
    let moved = pose.compose(&Pose2::new(dx, dy, dtheta));
    Pose2::new(moved.x_m, moved.y_m, normalize_angle(moved.theta_rad))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive(path: &[(f64, f64)], start: Pose2, steps: usize) -> (Pose2, FollowStatus, f64) {
        drive_with(&PurePursuitOptions::default(), path, start, steps)
    }

    fn drive_with(
        opts: &PurePursuitOptions,
        path: &[(f64, f64)],
        start: Pose2,
        steps: usize,
    ) -> (Pose2, FollowStatus, f64) {
        let mut f = PathFollower::new(path.to_vec(), opts).unwrap();
        let mut pose = start;
        let dt = 0.05;
        let mut worst_lateral: f64 = 0.0;
        for _ in 0..steps {
            let c = f.command(&pose, dt);
            assert!(c.linear_mps >= 0.0 && c.linear_mps <= opts.max_speed_mps + 1e-12);
            assert!(c.angular_rps.abs() <= opts.max_turn_rate_rps + 1e-12);
            if c.status == FollowStatus::Arrived {
                return (pose, c.status, worst_lateral);
            }
            pose = integrate_unicycle(&pose, c.linear_mps, c.angular_rps, dt);
            // Distance from the polyline.
            let d = path
                .windows(2)
                .map(|w| {
                    let (a, b) = (w[0], w[1]);
                    let (ex, ey) = (b.0 - a.0, b.1 - a.1);
                    let t = (((pose.x_m - a.0) * ex + (pose.y_m - a.1) * ey) / (ex * ex + ey * ey))
                        .clamp(0.0, 1.0);
                    (pose.x_m - a.0 - t * ex).hypot(pose.y_m - a.1 - t * ey)
                })
                .fold(f64::INFINITY, f64::min);
            worst_lateral = worst_lateral.max(d);
        }
        (pose, FollowStatus::Following, worst_lateral)
    }

    #[test]
    fn follows_an_l_shaped_path_to_the_goal() {
        let path = vec![(0.0, 0.0), (3.0, 0.0), (3.0, 3.0)];
        let (pose, status, lateral) = drive(&path, Pose2::new(0.0, 0.0, 0.0), 2000);
        assert_eq!(status, FollowStatus::Arrived);
        assert!(
            (pose.x_m - 3.0).hypot(pose.y_m - 3.0) <= 0.15 + 1e-9,
            "{pose:?}"
        );
        assert!(lateral < 0.4, "cut the corner by {lateral} m");
    }

    /// A path through a doorway that turns right after it (the jamb at the inside of the
    /// corner, 0.3 m from the waypoint, a 0.25 m body): plain pure pursuit with the
    /// agent's 0.4 m lookahead cuts the corner (8 cm here, turning in place part of the
    /// way; up to 0.41 · lookahead on a smooth arc); stopping the lookahead at the corner
    /// keeps the robot within 5 cm of the path.
    #[test]
    fn does_not_cut_the_inside_of_a_corner() {
        let path = vec![(0.0, 0.0), (3.0, 0.0), (3.0, 3.0)];
        for lookahead_m in [0.4, 0.5] {
            let opts = PurePursuitOptions {
                lookahead_m,
                ..PurePursuitOptions::default()
            };
            let (pose, status, lateral) = drive_with(&opts, &path, Pose2::new(0.0, 0.0, 0.0), 2000);
            assert_eq!(status, FollowStatus::Arrived, "{pose:?}");
            assert!(
                lateral < 0.05,
                "lookahead {lookahead_m}: cut the corner by {lateral} m"
            );
            let plain = PurePursuitOptions {
                corner_angle_rad: std::f64::consts::PI,
                ..opts
            };
            let (_, _, cut) = drive_with(&plain, &path, Pose2::new(0.0, 0.0, 0.0), 2000);
            eprintln!("lookahead {lookahead_m}: {lateral:.3} m off the path, plain {cut:.3} m");
            assert!(cut > 0.05, "plain pure pursuit cut it by {cut} m");
        }
    }

    /// Gentle bends are no corners: followed at speed as before.
    #[test]
    fn gentle_bends_are_not_slowed_for() {
        let opts = PurePursuitOptions::default();
        let mut f = PathFollower::new(vec![(0.0, 0.0), (2.0, 0.0), (4.0, 0.5)], &opts).unwrap();
        f.last_speed_mps = opts.max_speed_mps;
        let c = f.command(&Pose2::new(1.7, 0.0, 0.0), 0.05);
        assert!(c.linear_mps > 0.45, "{c:?}");
    }

    #[test]
    fn turns_in_place_when_facing_away() {
        let opts = PurePursuitOptions::default();
        let mut f = PathFollower::new(vec![(0.0, 0.0), (2.0, 0.0)], &opts).unwrap();
        let c = f.command(&Pose2::new(0.0, 0.0, std::f64::consts::PI), 0.1);
        assert_eq!(c.linear_mps, 0.0);
        assert!((c.angular_rps.abs() - opts.max_turn_rate_rps).abs() < 1e-12);
        let (pose, status, _) = drive(
            &[(0.0, 0.0), (2.0, 0.0)],
            Pose2::new(0.0, 0.0, std::f64::consts::PI),
            2000,
        );
        assert_eq!(status, FollowStatus::Arrived);
        assert!((pose.x_m - 2.0).abs() < 0.2);
    }

    #[test]
    fn acceleration_is_limited() {
        let opts = PurePursuitOptions::default();
        let mut f = PathFollower::new(vec![(0.0, 0.0), (10.0, 0.0)], &opts).unwrap();
        let c1 = f.command(&Pose2::IDENTITY, 0.1);
        assert!((c1.linear_mps - 0.1).abs() < 1e-12, "{c1:?}");
        let c2 = f.command(&Pose2::IDENTITY, 0.1);
        assert!((c2.linear_mps - 0.2).abs() < 1e-12, "{c2:?}");
    }

    #[test]
    fn rejects_empty_or_non_finite_paths() {
        let o = PurePursuitOptions::default();
        assert!(PathFollower::new(vec![], &o).is_err());
        assert!(PathFollower::new(vec![(f64::NAN, 0.0)], &o).is_err());
        let bad = PurePursuitOptions {
            lookahead_m: 0.0,
            ..o
        };
        assert!(PathFollower::new(vec![(0.0, 0.0)], &bad).is_err());
    }

    #[test]
    fn unicycle_integration_is_exact_on_a_circle() {
        // Quarter circle of radius 1.
        let mut p = Pose2::IDENTITY;
        for _ in 0..100 {
            p = integrate_unicycle(
                &p,
                std::f64::consts::FRAC_PI_2 / 100.0,
                std::f64::consts::FRAC_PI_2 / 100.0,
                1.0,
            );
        }
        assert!(
            (p.x_m - 1.0).abs() < 1e-9 && (p.y_m - 1.0).abs() < 1e-9,
            "{p:?}"
        );
    }
}
