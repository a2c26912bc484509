//! A planar laser range finder (180° by default): one ray cast per beam (the nearer of the
//! grid and another robot's body, [`Scene::cast`]), Gaussian range noise, and dropouts
//! reported as invalid (NaN) returns. A beam that hits nothing within
//! range reports exactly `range_max_m` ("no return", as the SLAM input defines it).

use meshslam_slam::{LaserScanInput, Pose2};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::gaussian;
use crate::robot::Scene;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaserParams {
    pub beams: usize,
    pub fov_rad: f64,
    pub range_max_m: f64,
    pub range_noise_std_m: f64,
    /// Probability that a beam returns nothing valid.
    pub dropout_probability: f64,
    pub robot_from_laser: Pose2,
}

impl Default for LaserParams {
    /// A SICK LMS200-class scanner: 181 beams over 180°, 30 m, 1 cm noise, 0.5 % dropouts.
    fn default() -> Self {
        Self {
            beams: 181,
            fov_rad: std::f64::consts::PI,
            range_max_m: 30.0,
            range_noise_std_m: 0.01,
            dropout_probability: 0.005,
            robot_from_laser: Pose2::new(0.1, 0.0, 0.0),
        }
    }
}

/// One scan from the robot at `world_from_robot` in `scene` (which excludes its own body).
pub fn laser_scan(
    scene: &Scene<'_>,
    world_from_robot: &Pose2,
    params: &LaserParams,
    stamp_ns: u64,
    rng: &mut impl Rng,
) -> LaserScanInput {
    let world_from_laser = world_from_robot.compose(&params.robot_from_laser);
    let increment = if params.beams > 1 {
        params.fov_rad / (params.beams - 1) as f64
    } else {
        0.0
    };
    let angle_min = -params.fov_rad / 2.0;
    let origin = [world_from_laser.x_m, world_from_laser.y_m];
    let max = params.range_max_m;
    let ranges_m = (0..params.beams)
        .map(|i| {
            let a = world_from_laser.theta_rad + angle_min + i as f64 * increment;
            let hit = scene.cast(origin, a, max);
            // Draw both samples for every beam so the RNG stream does not depend on hits.
            let dropout = rng.random_bool(params.dropout_probability.clamp(0.0, 1.0));
            let noise = gaussian(rng, params.range_noise_std_m);
            match hit {
                _ if dropout => f32::NAN,
                None => max as f32,
                Some(range_m) => (range_m + noise).clamp(0.0, max) as f32,
            }
        })
        .collect();
    LaserScanInput {
        stamp_ns,
        angle_min_rad: angle_min,
        angle_increment_rad: increment,
        range_max_m: max,
        ranges_m,
        robot_from_laser: params.robot_from_laser,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::robot::Disc;
    use crate::sensors::{SonarParams, sonar_ring};
    use crate::world::{Cell, World};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn room() -> World {
        let mut w = World::new(0.05, 0.0, 0.0, 200, 200, Cell::Wall).unwrap();
        w.fill_cells(1, 1, 199, 199, Cell::Free);
        w
    }

    fn body(x: f64, y: f64) -> Disc {
        Disc {
            centre_m: [x, y],
            radius_m: 0.25,
        }
    }

    #[test]
    fn a_beam_towards_another_robot_returns_the_range_to_its_disc_not_to_itself() {
        let w = room();
        let clean = LaserParams {
            range_noise_std_m: 0.0,
            dropout_probability: 0.0,
            ..LaserParams::default()
        };
        // Robot 0 at (2, 5) facing +x, laser 0.1 m ahead of its centre; robot 1 at (5, 5.1).
        let me = Pose2::new(2.0, 5.0, 0.0);
        let bodies = [body(2.0, 5.0), body(5.0, 5.1)];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let scan = laser_scan(&Scene::new(&w, &bodies, 0), &me, &clean, 0, &mut rng);
        let mid = scan.ranges_m[90];
        // The centre beam runs along y = 5 from x = 2.1: enters the disc at
        // x = 5 - sqrt(0.25² - 0.1²).
        let expect = 5.0 - (0.25f64.powi(2) - 0.1f64.powi(2)).sqrt() - 2.1;
        assert!((f64::from(mid) - expect).abs() < 1e-5, "{mid} vs {expect}");
        // The beams beside the disc and all others see the walls as without robot 1; the
        // observer's own disc (the laser is inside it) is never a return.
        let alone = laser_scan(&Scene::world_only(&w), &me, &clean, 0, &mut rng);
        let differ: Vec<usize> = (0..181)
            .filter(|&i| scan.ranges_m[i] != alone.ranges_m[i])
            .collect();
        assert!(
            !differ.is_empty() && differ.iter().all(|i| (80..=100).contains(i)),
            "{differ:?}"
        );
        assert!(
            alone.ranges_m.iter().all(|&r| r > 1.0),
            "not itself: {:?}",
            alone.ranges_m
        );
        let mine_only = [body(2.0, 5.0)];
        let own = laser_scan(&Scene::new(&w, &mine_only, 0), &me, &clean, 0, &mut rng);
        assert_eq!(own.ranges_m, alone.ranges_m);

        // The sonar ring hears robot 1 too: transducer 0 (0.2 m ahead, facing +x).
        let sonar = SonarParams {
            range_noise_std_m: 0.0,
            ..SonarParams::default()
        };
        let s = sonar_ring(&Scene::new(&w, &bodies, 0), &me, &sonar, 0, &mut rng);
        let r0 = f64::from(s.readings[0].1);
        assert!(r0 < 2.8 && r0 > 2.5, "{r0}");
        let s = sonar_ring(&Scene::new(&w, &mine_only, 0), &me, &sonar, 0, &mut rng);
        assert!(
            s.readings[0].1.is_infinite(),
            "the wall is 7.75 m away, beyond 5 m"
        );
    }
}
