//! The built-in synthetic drive: a differential-drive robot circling the pillar of a
//! [`RoomWorld`], with a ray-cast laser, drifting wheel odometry and a biased gyro. All noise
//! comes from a ChaCha RNG seeded from `(seed, robot_id)`, so a run is reproducible.

use std::f64::consts::{FRAC_PI_2, PI};

use meshslam_slam::pose::{Pose2, normalize_angle};
use meshslam_slam::sensor::{GyroInput, LaserScanInput, OdometryInput};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::world::RoomWorld;
use super::{DriveError, Motion, OdometrySample, SensorDriver};

/// Beams of the synthetic laser (1° over 180°, like the SICK LMS of the paper's robots).
pub const SCAN_BEAMS: usize = 181;
/// Largest range the synthetic laser reports.
pub const SCAN_RANGE_MAX_M: f64 = 10.0;
const ROBOT_RADIUS_M: f64 = 0.25;
const CRUISE_SPEED_MPS: f64 = 0.5;
const MAX_STEP_S: f64 = 0.2;

/// Parameters of the synthetic drive.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticParams {
    pub seed: u64,
    pub robot_id: u16,
    pub room_width_m: f64,
    pub room_height_m: f64,
}

/// Noise model (1-sigma values).
#[derive(Debug, Clone, Copy)]
struct Noise {
    range_sigma_m: f64,
    dropout_probability: f64,
    /// Relative wheel-speed noise.
    v_sigma_rel: f64,
    omega_sigma_radps: f64,
    gyro_sigma_radps: f64,
}

const NOISE: Noise = Noise {
    range_sigma_m: 0.01,
    dropout_probability: 0.005,
    v_sigma_rel: 0.02,
    omega_sigma_radps: 0.01,
    gyro_sigma_radps: 0.005,
};

/// See the module docs.
#[derive(Debug)]
pub struct SyntheticDrive {
    world: RoomWorld,
    rng: ChaCha8Rng,
    loop_radius_m: f64,
    /// Ground truth.
    world_from_robot: Pose2,
    odom_from_robot: Pose2,
    /// Systematic odometry errors of this robot (scale of v, bias of omega).
    v_scale: f64,
    omega_bias_radps: f64,
    gyro_bias_radps: f64,
    last_ns: Option<u64>,
    odometry: Option<OdometrySample>,
    gyro: Option<GyroInput>,
}

impl SyntheticDrive {
    pub fn new(params: &SyntheticParams) -> Self {
        let world = RoomWorld::new(
            params.room_width_m,
            params.room_height_m,
            params.room_width_m * 0.2,
            params.room_height_m * 0.2,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(
            params.seed ^ (u64::from(params.robot_id).wrapping_mul(0x9E37_79B9_7F4A_7C15)),
        );
        // Robots loop at different radii and start at different phases.
        let inner = 0.5 * params.room_height_m * 0.2 + 4.0 * ROBOT_RADIUS_M;
        let outer = 0.5 * params.room_height_m - 3.0 * ROBOT_RADIUS_M;
        let lanes = 3.0;
        let lane = f64::from(params.robot_id % 3);
        let loop_radius_m = inner + (outer - inner).max(0.0) * (lane + 0.5) / lanes;
        let phase = f64::from(params.robot_id) * 2.399_963; // golden angle
        let world_from_robot = Pose2::new(
            loop_radius_m * phase.cos(),
            loop_radius_m * phase.sin(),
            normalize_angle(phase + FRAC_PI_2),
        );
        let mut unit = || -> f64 { StandardNormal.sample(&mut rng) };
        let v_scale = 1.0 + 0.01 * unit();
        let omega_bias_radps = 0.005 * unit();
        let gyro_bias_radps = 0.002 * unit();
        Self {
            world,
            rng,
            loop_radius_m,
            world_from_robot,
            odom_from_robot: Pose2::new(0.0, 0.0, 0.0),
            v_scale,
            omega_bias_radps,
            gyro_bias_radps,
            last_ns: None,
            odometry: None,
            gyro: None,
        }
    }

    /// Ground-truth pose in the world (room) frame.
    pub fn world_from_robot(&self) -> Pose2 {
        self.world_from_robot
    }

    pub fn world(&self) -> &RoomWorld {
        &self.world
    }

    /// The loop controller: hold the circle of radius `loop_radius_m` counter-clockwise.
    fn autonomous_twist(&self) -> (f64, f64) {
        let p = self.world_from_robot;
        let r = p.x_m.hypot(p.y_m);
        let phase = p.y_m.atan2(p.x_m);
        let radial_error = r - self.loop_radius_m;
        let desired = phase + FRAC_PI_2 + (0.8 * radial_error).clamp(-0.6, 0.6);
        let heading_error = normalize_angle(desired - p.theta_rad);
        let curvature = 1.0 / self.loop_radius_m.max(0.1);
        let omega = CRUISE_SPEED_MPS * curvature + 1.5 * heading_error;
        (CRUISE_SPEED_MPS, omega.clamp(-1.5, 1.5))
    }

    fn gaussian(&mut self, sigma: f64) -> f64 {
        let z: f64 = StandardNormal.sample(&mut self.rng);
        sigma * z
    }
}

impl SensorDriver for SyntheticDrive {
    fn name(&self) -> &'static str {
        "synthetic"
    }

    fn steerable(&self) -> bool {
        true
    }

    fn step(&mut self, now_ns: u64, motion: Motion) -> Result<(), DriveError> {
        let dt_s = match self.last_ns {
            Some(last) => ((now_ns.saturating_sub(last)) as f64 * 1e-9).min(MAX_STEP_S),
            None => 0.0,
        };
        self.last_ns = Some(now_ns);
        let (v_cmd, omega_cmd) = match motion {
            Motion::Autonomous => self.autonomous_twist(),
            Motion::Twist { v_mps, omega_radps } => (v_mps, omega_radps),
            Motion::Stop => (0.0, 0.0),
        };
        // True motion, blocked by walls: a bumper stop, not a teleport.
        let delta = Pose2::new(v_cmd * dt_s, 0.0, omega_cmd * dt_s);
        let next = self.world_from_robot.compose(&delta);
        let (v_true, omega_true) = if self.world.is_free((next.x_m, next.y_m), ROBOT_RADIUS_M) {
            self.world_from_robot = next;
            (v_cmd, omega_cmd)
        } else {
            // Rotating in place is always allowed.
            self.world_from_robot =
                self.world_from_robot
                    .compose(&Pose2::new(0.0, 0.0, omega_cmd * dt_s));
            (0.0, omega_cmd)
        };
        // Wheel odometry: systematic scale/bias plus noise, only while the wheels turn.
        let moving = v_true != 0.0 || omega_true != 0.0;
        let (v_meas, omega_meas) = if moving {
            let v = v_true * self.v_scale + self.gaussian(NOISE.v_sigma_rel * v_true);
            let w = omega_true + self.omega_bias_radps + self.gaussian(NOISE.omega_sigma_radps);
            (v, w)
        } else {
            (0.0, 0.0)
        };
        self.odom_from_robot =
            self.odom_from_robot
                .compose(&Pose2::new(v_meas * dt_s, 0.0, omega_meas * dt_s));
        self.odometry = Some(OdometrySample {
            odometry: OdometryInput {
                stamp_ns: now_ns,
                odom_from_robot: self.odom_from_robot,
            },
            v_mps: v_meas,
            omega_radps: omega_meas,
        });
        let gyro_noise = self.gaussian(NOISE.gyro_sigma_radps);
        self.gyro = Some(GyroInput {
            stamp_ns: now_ns,
            yaw_rate_radps: omega_true + self.gyro_bias_radps + gyro_noise,
        });
        Ok(())
    }

    fn odometry(&self) -> Option<OdometrySample> {
        self.odometry
    }

    fn gyro(&self) -> Option<GyroInput> {
        self.gyro
    }

    fn take_scan(&mut self) -> Result<Option<LaserScanInput>, DriveError> {
        let Some(stamp_ns) = self.last_ns else {
            return Ok(None);
        };
        let angle_min_rad = -FRAC_PI_2;
        #[allow(clippy::cast_precision_loss)]
        let angle_increment_rad = PI / (SCAN_BEAMS - 1) as f64;
        let pose = self.world_from_robot;
        let mut ranges_m = Vec::with_capacity(SCAN_BEAMS);
        for i in 0..SCAN_BEAMS {
            #[allow(clippy::cast_precision_loss)]
            let angle = pose.theta_rad + angle_min_rad + angle_increment_rad * i as f64;
            let dropout = rand::Rng::random_bool(&mut self.rng, NOISE.dropout_probability);
            let range = match self
                .world
                .cast((pose.x_m, pose.y_m), angle, SCAN_RANGE_MAX_M)
            {
                Some(d) if !dropout => {
                    (d + self.gaussian(NOISE.range_sigma_m)).clamp(0.0, SCAN_RANGE_MAX_M)
                }
                // No return: reported at max range (see LaserScanInput).
                _ => SCAN_RANGE_MAX_M,
            };
            #[allow(clippy::cast_possible_truncation)]
            ranges_m.push(range as f32);
        }
        Ok(Some(LaserScanInput {
            stamp_ns,
            angle_min_rad,
            angle_increment_rad,
            range_max_m: SCAN_RANGE_MAX_M,
            ranges_m,
            robot_from_laser: Pose2::new(0.0, 0.0, 0.0),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive(seed: u64) -> SyntheticDrive {
        SyntheticDrive::new(&SyntheticParams {
            seed,
            robot_id: 1,
            room_width_m: 12.0,
            room_height_m: 9.0,
        })
    }

    fn run(d: &mut SyntheticDrive, seconds: u64, motion: Motion) {
        let start = d.last_ns.unwrap_or(0);
        for k in 1..=(seconds * 50) {
            d.step(start + k * 20_000_000, motion).unwrap();
        }
    }

    #[test]
    fn same_seed_same_readings() {
        let (mut a, mut b) = (drive(7), drive(7));
        run(&mut a, 5, Motion::Autonomous);
        run(&mut b, 5, Motion::Autonomous);
        assert_eq!(a.odometry(), b.odometry());
        assert_eq!(a.take_scan().unwrap(), b.take_scan().unwrap());
        let mut c = drive(8);
        run(&mut c, 5, Motion::Autonomous);
        assert_ne!(a.odometry(), c.odometry());
    }

    #[test]
    fn loop_stays_free_and_returns_near_its_start() {
        let mut d = drive(1);
        d.step(0, Motion::Autonomous).unwrap();
        let start = d.world_from_robot();
        let period_s = 2.0 * PI * d.loop_radius_m / CRUISE_SPEED_MPS;
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        run(&mut d, period_s.round() as u64, Motion::Autonomous);
        let end = d.world_from_robot();
        assert!(d.world.is_free((end.x_m, end.y_m), ROBOT_RADIUS_M));
        assert!(
            start.between(&end).translation_norm_m() < 0.6,
            "{start:?} -> {end:?}"
        );
        // Odometry drifted but followed roughly the same loop length.
        let odo = d.odometry().unwrap().odometry.odom_from_robot;
        assert!(odo.translation_norm_m() < 2.0, "{odo:?}");
    }

    #[test]
    fn scan_sees_walls_at_true_ranges() {
        let mut d = drive(3);
        d.step(0, Motion::Stop).unwrap();
        let scan = d.take_scan().unwrap().unwrap();
        assert_eq!(scan.ranges_m.len(), SCAN_BEAMS);
        let pose = d.world_from_robot();
        let centre = d
            .world
            .cast((pose.x_m, pose.y_m), pose.theta_rad, SCAN_RANGE_MAX_M)
            .map_or(SCAN_RANGE_MAX_M, |r| r);
        let measured = f64::from(scan.ranges_m[90]);
        assert!((measured - centre).abs() < 0.1 || measured >= SCAN_RANGE_MAX_M - 1e-6);
    }

    #[test]
    fn stop_means_no_motion_and_walls_block() {
        let mut d = drive(4);
        d.step(0, Motion::Stop).unwrap();
        let before = d.world_from_robot();
        run(&mut d, 2, Motion::Stop);
        assert_eq!(before, d.world_from_robot());
        assert_eq!(d.odometry().unwrap().v_mps, 0.0);
        // Full speed ahead for a minute ends against a wall, never inside it.
        run(
            &mut d,
            60,
            Motion::Twist {
                v_mps: 1.0,
                omega_radps: 0.0,
            },
        );
        let p = d.world_from_robot();
        assert!(d.world.is_free((p.x_m, p.y_m), ROBOT_RADIUS_M));
    }
}
