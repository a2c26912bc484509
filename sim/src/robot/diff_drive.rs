//! A differential-drive robot: a disc driven by (v, ω) commands within speed and
//! acceleration limits, integrated exactly along arcs, stopping or sliding at obstacles
//! (the grid's and other robots' bodies, both through a [`Scene`]). Its pose is the
//! ground truth that sensors observe and metrics score against.

use meshslam_slam::{Pose2, normalize_angle};
use serde::{Deserialize, Serialize};

use super::scene::{Disc, Scene};
use crate::world::World;

/// What the robot does when a motion step would overlap an obstacle (the grid or another
/// robot's disc: one policy for both).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionResponse {
    /// Stay where it is (it may still turn in place) and drop its speed to zero.
    Stop,
    /// Keep whichever axis-aligned part of the motion is free (slides along walls).
    #[default]
    Slide,
}

/// Body and limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiffDriveParams {
    pub radius_m: f64,
    pub max_speed_mps: f64,
    pub max_yaw_rate_radps: f64,
    pub max_accel_mps2: f64,
    pub max_yaw_accel_radps2: f64,
    pub collision: CollisionResponse,
}

impl Default for DiffDriveParams {
    /// A Pioneer-class SAR robot: 0.25 m radius, 1 m/s, 90 °/s.
    fn default() -> Self {
        Self {
            radius_m: 0.25,
            max_speed_mps: 1.0,
            max_yaw_rate_radps: std::f64::consts::FRAC_PI_2,
            max_accel_mps2: 1.0,
            max_yaw_accel_radps2: 3.0,
            collision: CollisionResponse::Slide,
        }
    }
}

/// A motion command: forward speed and yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VelocityCommand {
    pub v_mps: f64,
    pub omega_radps: f64,
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutcome {
    /// Distance the body travelled.
    pub moved_m: f64,
    /// Whether the grid (wall, rubble, unknown) stopped or deflected it.
    pub collided: bool,
    /// Whether another robot's body stopped or deflected it.
    pub collided_robot: bool,
}

/// A differential-drive robot in a world.
#[derive(Debug, Clone, PartialEq)]
pub struct DiffDrive {
    params: DiffDriveParams,
    world_from_robot: Pose2,
    v_mps: f64,
    omega_radps: f64,
    distance_m: f64,
    collisions: u64,
    robot_collisions: u64,
}

impl DiffDrive {
    #[must_use]
    pub fn new(params: DiffDriveParams, world_from_robot: Pose2) -> Self {
        Self {
            params,
            world_from_robot,
            v_mps: 0.0,
            omega_radps: 0.0,
            distance_m: 0.0,
            collisions: 0,
            robot_collisions: 0,
        }
    }

    #[must_use]
    pub fn params(&self) -> &DiffDriveParams {
        &self.params
    }
    /// Ground-truth pose.
    #[must_use]
    pub fn pose(&self) -> Pose2 {
        self.world_from_robot
    }
    /// Actual forward speed after limits and collisions.
    #[must_use]
    pub fn v_mps(&self) -> f64 {
        self.v_mps
    }
    /// Actual yaw rate (what a gyro measures).
    #[must_use]
    pub fn omega_radps(&self) -> f64 {
        self.omega_radps
    }
    /// The body on the floor at the true pose.
    #[must_use]
    pub fn body(&self) -> Disc {
        Disc {
            centre_m: [self.world_from_robot.x_m, self.world_from_robot.y_m],
            radius_m: self.params.radius_m,
        }
    }
    /// Total distance driven.
    #[must_use]
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }
    /// Steps in which the grid (walls, rubble, unknown) stopped or deflected the robot.
    #[must_use]
    pub fn collisions(&self) -> u64 {
        self.collisions
    }
    /// Steps in which another robot's body stopped or deflected it (a step blocked by
    /// both counts in both).
    #[must_use]
    pub fn robot_collisions(&self) -> u64 {
        self.robot_collisions
    }

    /// Moves the robot for `dt_s` under `cmd` (clamped to the speed limits, reached within
    /// the acceleration limits) among the obstacles of `scene`. Motion is split into
    /// sub-steps of at most half a cell, so the body never tunnels through a thin wall and
    /// stops within one sub-step of contact; a sub-step that would overlap an obstacle is
    /// refused (or slides, per [`CollisionResponse`]). The other robots stand still while
    /// this one moves (the mission moves them one after the other, in robot-id order).
    pub fn step(&mut self, scene: &Scene<'_>, cmd: VelocityCommand, dt_s: f64) -> StepOutcome {
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return StepOutcome::default();
        }
        let p = &self.params;
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let v_cmd = finite(cmd.v_mps).clamp(-p.max_speed_mps, p.max_speed_mps);
        let w_cmd = finite(cmd.omega_radps).clamp(-p.max_yaw_rate_radps, p.max_yaw_rate_radps);
        let dv = p.max_accel_mps2 * dt_s;
        let dw = p.max_yaw_accel_radps2 * dt_s;
        let v = self.v_mps + (v_cmd - self.v_mps).clamp(-dv, dv);
        let w = self.omega_radps + (w_cmd - self.omega_radps).clamp(-dw, dw);
        let half_cell = scene.world.resolution_m() / 2.0;
        let n = ((v.abs() * dt_s / half_cell)
            .max(w.abs() * dt_s / 0.1)
            .ceil() as usize)
            .max(1);
        let h = dt_s / n as f64;
        let mut out = StepOutcome::default();
        let mut v_actual = v;
        let radius = p.radius_m;
        let free = |from: &Pose2, to: &Pose2| {
            !scene
                .blocked([from.x_m, from.y_m], [to.x_m, to.y_m], radius)
                .any()
        };
        for _ in 0..n {
            let from = self.world_from_robot;
            let to = arc(&from, v_actual, w, h);
            let blocked = scene.blocked([from.x_m, from.y_m], [to.x_m, to.y_m], radius);
            let next = if !blocked.any() {
                to
            } else {
                out.collided |= blocked.world;
                out.collided_robot |= blocked.robot;
                let stay = Pose2::new(from.x_m, from.y_m, to.theta_rad);
                match p.collision {
                    CollisionResponse::Stop => {
                        v_actual = 0.0;
                        stay
                    }
                    CollisionResponse::Slide => {
                        let xs = Pose2::new(to.x_m, from.y_m, to.theta_rad);
                        let ys = Pose2::new(from.x_m, to.y_m, to.theta_rad);
                        if free(&from, &xs) {
                            xs
                        } else if free(&from, &ys) {
                            ys
                        } else {
                            stay
                        }
                    }
                }
            };
            out.moved_m += (next.x_m - from.x_m).hypot(next.y_m - from.y_m);
            self.world_from_robot = next;
        }
        self.collisions += u64::from(out.collided);
        self.robot_collisions += u64::from(out.collided_robot);
        if out.collided || out.collided_robot {
            // Stop: the robot halts. Slide: the wheels keep turning at the commanded speed
            // (the obstacle only removes the blocked part of the motion, as wheel slip
            // does), so a robot pushing along a wall keeps sliding instead of decaying to a
            // crawl step after step.
            if p.collision == CollisionResponse::Stop || out.moved_m == 0.0 {
                v_actual = 0.0;
            }
        }
        self.v_mps = v_actual;
        self.omega_radps = w;
        self.distance_m += out.moved_m;
        out
    }
}

/// Moves every robot one step of `dt_s` under its command, among the grid and the other
/// robots' bodies. The rule that makes the result independent of anything but the inputs:
/// robots move one after the other in index (robot-id) order, robot `i` against the
/// bodies of robots before it at their new poses and of robots after it at their old ones.
/// Returns the bodies where they ended, in the same order (what the sensors then see).
pub fn step_robots(
    world: &World,
    drives: &mut [&mut DiffDrive],
    commands: &[VelocityCommand],
    dt_s: f64,
) -> Vec<Disc> {
    let mut bodies: Vec<Disc> = drives.iter().map(|d| d.body()).collect();
    for (i, (drive, cmd)) in drives.iter_mut().zip(commands).enumerate() {
        drive.step(&Scene::new(world, &bodies, i), *cmd, dt_s);
        bodies[i] = drive.body();
    }
    bodies
}

/// Exact integration of constant (v, ω) for `dt_s` from `from`.
#[must_use]
pub fn arc(from: &Pose2, v_mps: f64, omega_radps: f64, dt_s: f64) -> Pose2 {
    let th = from.theta_rad;
    let dth = omega_radps * dt_s;
    if dth.abs() < 1e-9 {
        let (s, c) = (th + dth / 2.0).sin_cos();
        return Pose2::new(
            from.x_m + v_mps * dt_s * c,
            from.y_m + v_mps * dt_s * s,
            th + dth,
        );
    }
    let r = v_mps / omega_radps;
    Pose2::new(
        from.x_m + r * ((th + dth).sin() - th.sin()),
        from.y_m - r * ((th + dth).cos() - th.cos()),
        normalize_angle(th + dth),
    )
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::world::{Cell, World};
    use std::f64::consts::PI;

    #[test]
    fn arc_closes_a_circle() {
        let mut p = Pose2::new(1.0, 2.0, 0.3);
        for _ in 0..100 {
            p = arc(&p, 0.5, 2.0 * PI / 10.0, 0.1);
        }
        assert!(
            (p.x_m - 1.0).abs() < 1e-9 && (p.y_m - 2.0).abs() < 1e-9,
            "{p:?}"
        );
        assert!(normalize_angle(p.theta_rad - 0.3).abs() < 1e-9);
    }

    fn forward() -> VelocityCommand {
        VelocityCommand {
            v_mps: 1.0,
            omega_radps: 0.0,
        }
    }

    #[test]
    fn head_on_robots_stop_at_contact_and_count_it() {
        let mut w = World::new(0.05, 0.0, 0.0, 200, 200, Cell::Wall).unwrap();
        w.fill_cells(1, 1, 199, 199, Cell::Free);
        for collision in [CollisionResponse::Stop, CollisionResponse::Slide] {
            let params = DiffDriveParams {
                collision,
                ..DiffDriveParams::default()
            };
            let mut a = DiffDrive::new(params, Pose2::new(3.0, 5.0, 0.0));
            let mut b = DiffDrive::new(params, Pose2::new(7.0, 5.0, std::f64::consts::PI));
            for _ in 0..100 {
                step_robots(&w, &mut [&mut a, &mut b], &[forward(); 2], 0.05);
            }
            let gap = b.pose().x_m - a.pose().x_m - 2.0 * params.radius_m;
            // Stopped within one sub-step (half a cell) of contact, never overlapping.
            assert!((0.0..0.025).contains(&gap), "{collision:?}: gap {gap}");
            assert!((a.pose().y_m - 5.0).abs() < 1e-9 && (b.pose().y_m - 5.0).abs() < 1e-9);
            assert!(a.robot_collisions() > 0 && b.robot_collisions() > 0);
            assert_eq!((a.collisions(), b.collisions()), (0, 0), "no wall was hit");
            assert_eq!((a.v_mps(), b.v_mps()), (0.0, 0.0));
        }
    }

    #[test]
    fn a_robot_is_not_an_obstacle_to_itself_and_order_is_by_index() {
        let w = World::new(0.05, 0.0, 0.0, 200, 200, Cell::Free).unwrap();
        let mut a = DiffDrive::new(DiffDriveParams::default(), Pose2::new(3.0, 5.0, 0.0));
        let mut b = DiffDrive::new(DiffDriveParams::default(), Pose2::new(3.5, 5.0, 0.0));
        // Touching, both driving +x: a moves first, against b's old pose, so a is blocked
        // this tick although b then moves away in the same tick.
        a.v_mps = 1.0;
        b.v_mps = 1.0;
        let bodies = step_robots(&w, &mut [&mut a, &mut b], &[forward(); 2], 0.05);
        assert_eq!(a.robot_collisions(), 1);
        assert_eq!(b.robot_collisions(), 0);
        assert_eq!(bodies[1], b.body());
        // Alone, a moves freely.
        let mut alone = DiffDrive::new(DiffDriveParams::default(), Pose2::new(3.0, 5.0, 0.0));
        step_robots(&w, &mut [&mut alone], &[forward()], 0.05);
        assert!(alone.pose().x_m > 3.0 && alone.robot_collisions() == 0);
    }

    #[test]
    fn limits_clamp_speed_and_acceleration() {
        let w = World::new(0.05, -50.0, -50.0, 2000, 2000, Cell::Free).unwrap();
        let mut r = DiffDrive::new(DiffDriveParams::default(), Pose2::IDENTITY);
        let cmd = VelocityCommand {
            v_mps: 5.0,
            omega_radps: 0.0,
        };
        r.step(&Scene::world_only(&w), cmd, 0.1);
        assert!(
            (r.v_mps() - 0.1).abs() < 1e-12,
            "accel limit: {}",
            r.v_mps()
        );
        for _ in 0..50 {
            r.step(&Scene::world_only(&w), cmd, 0.1);
        }
        assert!(
            (r.v_mps() - 1.0).abs() < 1e-12,
            "speed limit: {}",
            r.v_mps()
        );
    }
}
