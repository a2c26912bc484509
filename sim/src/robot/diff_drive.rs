//! A differential-drive robot: a disc driven by (v, ω) commands within speed and
//! acceleration limits, integrated exactly along arcs, stopping or sliding at obstacles.
//! Its pose is the ground truth that sensors observe and metrics score against.

use meshslam_slam::{Pose2, normalize_angle};
use serde::{Deserialize, Serialize};

use crate::world::World;

/// What the robot does when a motion step would overlap an obstacle.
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
    /// Whether an obstacle stopped or deflected it.
    pub collided: bool,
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
    /// Total distance driven.
    #[must_use]
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }
    /// Steps in which an obstacle stopped or deflected the robot.
    #[must_use]
    pub fn collisions(&self) -> u64 {
        self.collisions
    }

    /// Moves the robot for `dt_s` under `cmd` (clamped to the speed limits, reached within
    /// the acceleration limits). Motion is split into sub-steps of at most half a cell so
    /// the body never tunnels through a thin wall.
    pub fn step(&mut self, world: &World, cmd: VelocityCommand, dt_s: f64) -> StepOutcome {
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
        let half_cell = world.resolution_m() / 2.0;
        let n = ((v.abs() * dt_s / half_cell)
            .max(w.abs() * dt_s / 0.1)
            .ceil() as usize)
            .max(1);
        let h = dt_s / n as f64;
        let mut out = StepOutcome::default();
        let mut v_actual = v;
        for _ in 0..n {
            let from = self.world_from_robot;
            let to = arc(&from, v_actual, w, h);
            let next = if world.disc_is_free(to.x_m, to.y_m, p.radius_m) {
                to
            } else {
                out.collided = true;
                match p.collision {
                    CollisionResponse::Stop => {
                        v_actual = 0.0;
                        Pose2::new(from.x_m, from.y_m, to.theta_rad)
                    }
                    CollisionResponse::Slide => {
                        let xs = Pose2::new(to.x_m, from.y_m, to.theta_rad);
                        let ys = Pose2::new(from.x_m, to.y_m, to.theta_rad);
                        if world.disc_is_free(xs.x_m, xs.y_m, p.radius_m) {
                            xs
                        } else if world.disc_is_free(ys.x_m, ys.y_m, p.radius_m) {
                            ys
                        } else {
                            Pose2::new(from.x_m, from.y_m, to.theta_rad)
                        }
                    }
                }
            };
            out.moved_m += (next.x_m - from.x_m).hypot(next.y_m - from.y_m);
            self.world_from_robot = next;
        }
        if out.collided {
            self.collisions += 1;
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
    use crate::world::Cell;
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

    #[test]
    fn limits_clamp_speed_and_acceleration() {
        let w = World::new(0.05, -50.0, -50.0, 2000, 2000, Cell::Free).unwrap();
        let mut r = DiffDrive::new(DiffDriveParams::default(), Pose2::IDENTITY);
        let cmd = VelocityCommand {
            v_mps: 5.0,
            omega_radps: 0.0,
        };
        r.step(&w, cmd, 0.1);
        assert!(
            (r.v_mps() - 0.1).abs() < 1e-12,
            "accel limit: {}",
            r.v_mps()
        );
        for _ in 0..50 {
            r.step(&w, cmd, 0.1);
        }
        assert!(
            (r.v_mps() - 1.0).abs() < 1e-12,
            "speed limit: {}",
            r.v_mps()
        );
    }
}
