//! A sonar ring: transducers evenly spaced around the body, each reporting the nearest echo
//! within its cone (sampled by a few rays across it, each stopped by the grid or another
//! robot's body: [`Scene::cast`]) with Gaussian noise; no echo within
//! range is reported as infinity.

use meshslam_slam::{Pose2, SonarInput};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::gaussian;
use crate::robot::Scene;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SonarParams {
    pub count: usize,
    /// Distance of the transducers from the robot's centre.
    pub ring_radius_m: f64,
    pub range_max_m: f64,
    pub beam_width_rad: f64,
    /// Rays cast across each cone (at least 1).
    pub rays_per_cone: usize,
    pub range_noise_std_m: f64,
}

impl Default for SonarParams {
    /// A Pioneer-style ring of 16 transducers, 5 m, 30° cones, 2 cm noise.
    fn default() -> Self {
        Self {
            count: 16,
            ring_radius_m: 0.2,
            range_max_m: 5.0,
            beam_width_rad: 30f64.to_radians(),
            rays_per_cone: 5,
            range_noise_std_m: 0.02,
        }
    }
}

/// One reading of the whole ring in `scene` (which excludes the robot's own body).
pub fn sonar_ring(
    scene: &Scene<'_>,
    world_from_robot: &Pose2,
    params: &SonarParams,
    stamp_ns: u64,
    rng: &mut impl Rng,
) -> SonarInput {
    let rays = params.rays_per_cone.max(1);
    let readings = (0..params.count)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / params.count as f64;
            let robot_from_sonar = Pose2::new(
                params.ring_radius_m * a.cos(),
                params.ring_radius_m * a.sin(),
                a,
            );
            let ws = world_from_robot.compose(&robot_from_sonar);
            let nearest = (0..rays)
                .filter_map(|j| {
                    let off = if rays == 1 {
                        0.0
                    } else {
                        params.beam_width_rad * (j as f64 / (rays - 1) as f64 - 0.5)
                    };
                    scene.cast([ws.x_m, ws.y_m], ws.theta_rad + off, params.range_max_m)
                })
                .fold(f64::INFINITY, f64::min);
            let noise = gaussian(rng, params.range_noise_std_m);
            let range = if nearest.is_finite() {
                (nearest + noise).clamp(0.0, params.range_max_m) as f32
            } else {
                f32::INFINITY
            };
            (robot_from_sonar, range)
        })
        .collect();
    SonarInput {
        stamp_ns,
        readings,
        range_max_m: params.range_max_m,
        beam_width_rad: params.beam_width_rad,
    }
}
