//! Synthetic worlds for the local SLAM tests: walls as segments, a ray-casting laser with
//! seeded noise, and wheel odometry with a systematic drift.

use meshslam_slam::{LaserScanInput, OdometryInput, Pose2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

pub type Segment = ((f64, f64), (f64, f64));

/// A closed room with a few obstacles; wall coordinates deliberately off the 5 cm lattice.
pub fn room() -> Vec<Segment> {
    vec![
        ((-4.013, -3.031), (5.017, -3.031)),
        ((5.017, -3.031), (5.017, 1.0)),
        ((5.017, 1.0), (2.0, 4.009)),
        ((2.0, 4.009), (-4.013, 4.009)),
        ((-4.013, 4.009), (-4.013, -3.031)),
        ((1.0, 0.512), (1.5, 0.512)),
        ((1.5, 0.512), (1.5, 1.2)),
        ((-2.5, -1.0), (-2.0, -1.5)),
    ]
}

/// A 30 m corridor, 2 m wide, with door niches at irregular spacing on both sides (they
/// make the along-corridor direction observable, as real corridors' doors do).
pub fn corridor() -> Vec<Segment> {
    let mut walls = Vec::new();
    let (y_lo, y_hi) = (-1.013, 1.007);
    let niches_lo = [2.1, 5.7, 8.2, 12.9, 16.3, 19.8, 24.4, 27.1];
    let niches_hi = [3.4, 7.1, 10.6, 14.2, 18.9, 22.0, 25.6];
    let mut side = |y: f64, niches: &[f64], depth: f64| {
        let mut x = -2.0;
        for &n in niches {
            walls.push(((x, y), (n, y)));
            walls.push(((n, y), (n, y + depth)));
            walls.push(((n, y + depth), (n + 0.9, y + depth)));
            walls.push(((n + 0.9, y + depth), (n + 0.9, y)));
            x = n + 0.9;
        }
        walls.push(((x, y), (32.0, y)));
    };
    side(y_lo, &niches_lo, -0.4);
    side(y_hi, &niches_hi, 0.4);
    walls.push(((-2.0, y_lo), (-2.0, y_hi)));
    walls.push(((32.0, y_lo), (32.0, y_hi)));
    walls
}

/// Distance along the ray from `(x, y)` in direction `a` to the nearest wall.
pub fn cast(walls: &[Segment], x: f64, y: f64, a: f64) -> f64 {
    let (dx, dy) = (a.cos(), a.sin());
    let mut best = f64::INFINITY;
    for &((x1, y1), (x2, y2)) in walls {
        let (ex, ey) = (x2 - x1, y2 - y1);
        let den = dx * ey - dy * ex;
        if den.abs() < 1e-12 {
            continue;
        }
        let (wx, wy) = (x1 - x, y1 - y);
        let t = (wx * ey - wy * ex) / den;
        let u = (wx * dy - wy * dx) / den;
        if t > 1e-9 && (0.0..=1.0).contains(&u) {
            best = best.min(t);
        }
    }
    best
}

/// A simulated 180° laser (1° steps, like the benchmark logs), range max 20 m, Gaussian
/// range noise.
pub struct Laser {
    rng: ChaCha8Rng,
    noise: Normal<f64>,
}

impl Laser {
    pub fn new(seed: u64, sigma_m: f64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise: Normal::new(0.0, sigma_m).unwrap(),
        }
    }

    pub fn scan(
        &mut self,
        walls: &[Segment],
        world_from_robot: &Pose2,
        stamp_ns: u64,
    ) -> LaserScanInput {
        let range_max_m = 20.0;
        let ranges_m = (0..180)
            .map(|i| {
                let a = world_from_robot.theta_rad - std::f64::consts::FRAC_PI_2
                    + f64::from(i).to_radians();
                let r = cast(walls, world_from_robot.x_m, world_from_robot.y_m, a);
                if r >= range_max_m {
                    range_max_m as f32
                } else {
                    (r + self.noise.sample(&mut self.rng)) as f32
                }
            })
            .collect();
        LaserScanInput {
            stamp_ns,
            angle_min_rad: -std::f64::consts::FRAC_PI_2,
            angle_increment_rad: 1f64.to_radians(),
            range_max_m,
            ranges_m,
            robot_from_laser: Pose2::IDENTITY,
        }
    }
}

/// Wheel odometry that integrates true increments with a scale error on translation and a
/// heading drift proportional to the distance travelled.
pub struct DriftingOdometry {
    pub odom_from_robot: Pose2,
    last_truth: Option<Pose2>,
    pub scale: f64,
    pub heading_drift_rad_per_m: f64,
}

impl DriftingOdometry {
    pub fn new(scale: f64, heading_drift_rad_per_m: f64) -> Self {
        Self {
            odom_from_robot: Pose2::IDENTITY,
            last_truth: None,
            scale,
            heading_drift_rad_per_m,
        }
    }

    pub fn update(&mut self, world_from_robot: &Pose2, stamp_ns: u64) -> OdometryInput {
        if let Some(last) = self.last_truth {
            let d = last.between(world_from_robot);
            let dist = d.translation_norm_m();
            let noisy = Pose2::new(
                d.x_m * self.scale,
                d.y_m * self.scale,
                d.theta_rad + self.heading_drift_rad_per_m * dist,
            );
            self.odom_from_robot = self.odom_from_robot * noisy;
        }
        self.last_truth = Some(*world_from_robot);
        OdometryInput {
            stamp_ns,
            odom_from_robot: self.odom_from_robot,
        }
    }
}

/// Ground-truth path through the corridor: along the middle with a gentle weave.
pub fn corridor_path(num: usize) -> Vec<Pose2> {
    (0..num)
        .map(|i| {
            let s = i as f64 * 0.05; // 5 cm per scan (0.5 m/s at 10 Hz)
            let y = 0.25 * (s * 0.4).sin();
            let heading = (0.25 * 0.4 * (s * 0.4).cos()).atan();
            Pose2::new(s, y, heading)
        })
        .collect()
}
