//! A camera that sees objects of interest: within its field of view and range, with a clear
//! line of sight from the lens to the object's centre (neither the grid nor another
//! robot's body in between, [`Scene::line_of_sight`]), each object appears as an upright
//! elliptical blob (pinhole projection of its width and height) of which the camera reports
//! the edge points, with Gaussian pixel noise, clipped to the image. What a real pipeline
//! would get from segmentation; the agent fits the ellipse
//! ([`meshslam_slam::ooi::fit_ellipse`]) and locates it ([`meshslam_slam::ooi::locate`]).

use meshslam_slam::Pose2;
use meshslam_slam::ooi::{CameraIntrinsics, ObjectKind};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::gaussian;
use crate::robot::Scene;
use crate::world::ObjectOfInterest;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraParams {
    pub robot_from_camera: Pose2,
    /// Height of the lens above the floor.
    pub height_m: f64,
    pub hfov_rad: f64,
    pub width_px: u32,
    pub height_px: u32,
    pub min_range_m: f64,
    pub max_range_m: f64,
    pub pixel_noise_std_px: f64,
    /// Edge points sampled around each blob (before clipping to the image).
    pub edge_points: usize,
    /// Fewest edge points inside the image for a detection to be reported.
    pub min_edge_points: usize,
}

impl Default for CameraParams {
    /// A 640 x 480 camera with a 60° horizontal field of view, 0.4 m above the floor, that
    /// makes out objects from 0.3 m to 8 m.
    fn default() -> Self {
        Self {
            robot_from_camera: Pose2::new(0.15, 0.0, 0.0),
            height_m: 0.4,
            hfov_rad: 60f64.to_radians(),
            width_px: 640,
            height_px: 480,
            min_range_m: 0.3,
            max_range_m: 8.0,
            pixel_noise_std_px: 0.5,
            edge_points: 48,
            min_edge_points: 12,
        }
    }
}

impl CameraParams {
    #[must_use]
    pub fn intrinsics(&self) -> CameraIntrinsics {
        CameraIntrinsics::from_fov(self.width_px, self.height_px, self.hfov_rad)
    }
}

/// The blob of one object in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraDetection {
    pub stamp_ns: u64,
    pub kind: ObjectKind,
    /// Edge points (column, row) in pixels, row 0 at the top.
    pub edge_points_px: Vec<[f64; 2]>,
    /// The object's physical width, which the classifier knows per kind.
    pub object_width_m: f64,
    /// Ground truth for scoring only (which object this was); an agent must not use it.
    pub truth_id: u32,
}

/// What the camera on the robot at `world_from_robot` in `scene` sees of `objects`, in
/// the order of `objects`.
pub fn camera_detections(
    scene: &Scene<'_>,
    world_from_robot: &Pose2,
    objects: &[ObjectOfInterest],
    params: &CameraParams,
    stamp_ns: u64,
    rng: &mut impl Rng,
) -> Vec<CameraDetection> {
    let k = params.intrinsics();
    let world_from_camera = world_from_robot.compose(&params.robot_from_camera);
    let camera_from_world = world_from_camera.inverse();
    let lens = [world_from_camera.x_m, world_from_camera.y_m];
    let (w, h) = (f64::from(params.width_px), f64::from(params.height_px));
    let mut out = Vec::new();
    for o in objects {
        let (x, y) = camera_from_world.transform_point(o.x_m, o.y_m);
        let range = x.hypot(y);
        if x <= 0.0 || range < params.min_range_m || range > params.max_range_m {
            continue;
        }
        if y.atan2(x).abs() > params.hfov_rad / 2.0 || !scene.line_of_sight(lens, [o.x_m, o.y_m]) {
            continue;
        }
        let u = k.cx_px - k.focal_px * y / x;
        let v = k.cy_px + k.focal_px * (params.height_m - o.height_m / 2.0) / x;
        let a = k.focal_px * o.radius_m / x;
        let b = k.focal_px * o.height_m / 2.0 / x;
        let n = params.edge_points.max(1);
        let mut pts = Vec::with_capacity(n);
        for i in 0..n {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            let px = u + a * t.cos() + gaussian(rng, params.pixel_noise_std_px);
            let py = v + b * t.sin() + gaussian(rng, params.pixel_noise_std_px);
            if (0.0..w).contains(&px) && (0.0..h).contains(&py) {
                pts.push([px, py]);
            }
        }
        if pts.len() >= params.min_edge_points.max(6) {
            out.push(CameraDetection {
                stamp_ns,
                kind: o.kind,
                edge_points_px: pts,
                object_width_m: 2.0 * o.radius_m,
                truth_id: o.id,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::robot::Disc;
    use crate::world::{Cell, World};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn another_robot_hides_an_object_and_the_observer_does_not() {
        let w = World::new(0.05, 0.0, 0.0, 200, 200, Cell::Free).unwrap();
        let victim = ObjectOfInterest {
            id: 7,
            kind: ObjectKind::Victim,
            x_m: 6.0,
            y_m: 5.0,
            radius_m: 0.25,
            height_m: 0.3,
        };
        let me = Pose2::new(2.0, 5.0, 0.0);
        let body = |x: f64| Disc {
            centre_m: [x, 5.0],
            radius_m: 0.25,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let p = CameraParams::default();
        let objects = [victim];
        let seen = |bodies: &[Disc], rng: &mut ChaCha8Rng| {
            camera_detections(&Scene::new(&w, bodies, 0), &me, &objects, &p, 0, rng).len()
        };
        assert_eq!(
            seen(&[body(2.0)], &mut rng),
            1,
            "its own body hides nothing"
        );
        assert_eq!(
            seen(&[body(2.0), body(4.0)], &mut rng),
            0,
            "robot 1 in between"
        );
        assert_eq!(
            seen(&[body(2.0), body(7.0)], &mut rng),
            1,
            "robot 1 behind it"
        );
    }
}
