//! From an ellipse in the image to a position on the map: the bearing comes from the
//! ellipse's centre column, the range from its apparent width and the object's known
//! width (pinhole camera), and the covariance from the pixel uncertainty of both plus the
//! robot's pose uncertainty, propagated to first order.

use crate::pose::Pose2;

use super::Ellipse;

/// Pinhole intrinsics (square pixels, no distortion). Image columns grow to the right
/// (towards the camera's -y), rows grow downwards.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraIntrinsics {
    pub focal_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
}

impl CameraIntrinsics {
    /// Intrinsics of an image `width_px` wide with horizontal field of view `hfov_rad`,
    /// principal point at the image centre.
    #[must_use]
    pub fn from_fov(width_px: u32, height_px: u32, hfov_rad: f64) -> Self {
        Self {
            focal_px: f64::from(width_px) / 2.0 / (hfov_rad / 2.0).tan(),
            cx_px: f64::from(width_px) / 2.0,
            cy_px: f64::from(height_px) / 2.0,
        }
    }
}

/// Uncertainties that go into a position estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocateNoise {
    /// Standard deviation of the fitted centre's column.
    pub centre_std_px: f64,
    /// Standard deviation of the fitted apparent width.
    pub width_std_px: f64,
    /// Covariance of `world_from_robot` (x, y, θ).
    pub pose_covariance: [[f64; 3]; 3],
}

impl LocateNoise {
    /// First-order fit uncertainties for `n` edge points with pixel noise `pixel_std_px`
    /// (centre ≈ σ √(2/n), full width ≈ 2σ √(2/n)), floored at a quarter pixel for model
    /// error, and a certain pose.
    #[must_use]
    pub fn from_pixel_noise(pixel_std_px: f64, n: usize) -> Self {
        let s = (pixel_std_px * (2.0 / n.max(1) as f64).sqrt()).max(0.25);
        Self {
            centre_std_px: s,
            width_std_px: 2.0 * s,
            pose_covariance: [[0.0; 3]; 3],
        }
    }
}

/// A located object: map position and its 2x2 covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OoiEstimate {
    pub position_m: [f64; 2],
    pub covariance_m2: [[f64; 2]; 2],
    pub range_m: f64,
    /// Bearing in the camera frame (left positive).
    pub bearing_rad: f64,
}

/// Why a detection could not be located.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocateError {
    #[error("apparent width {0} px is not positive")]
    NoWidth(f64),
    #[error("object width {0} m is not positive")]
    ObjectWidth(f64),
    #[error("the object is behind the camera")]
    Behind,
}

/// Locates the object whose image blob is `ellipse`, of known physical width
/// `object_width_m`, seen by a camera at `world_from_robot * robot_from_camera`.
///
/// # Errors
/// A degenerate apparent or physical width, or a bearing outside ±90°.
pub fn locate(
    ellipse: &Ellipse,
    intrinsics: &CameraIntrinsics,
    robot_from_camera: &Pose2,
    object_width_m: f64,
    world_from_robot: &Pose2,
    noise: &LocateNoise,
) -> Result<OoiEstimate, LocateError> {
    let width_px = 2.0 * ellipse.half_width_x();
    if width_px.is_nan() || width_px <= 0.0 {
        return Err(LocateError::NoWidth(width_px));
    }
    if object_width_m.is_nan() || object_width_m <= 0.0 {
        return Err(LocateError::ObjectWidth(object_width_m));
    }
    let f = intrinsics.focal_px;
    let bearing = (intrinsics.cx_px - ellipse.centre[0]).atan2(f);
    let cos_b = bearing.cos();
    if cos_b <= 1e-6 {
        return Err(LocateError::Behind);
    }
    // Depth along the optical axis from the pinhole model, then range along the ray.
    let depth = f * object_width_m / width_px;
    let range = depth / cos_b;
    let world_from_camera = world_from_robot.compose(robot_from_camera);
    let (px, py) = world_from_camera.transform_point(range * bearing.cos(), range * bearing.sin());
    // Measurement uncertainty in (range, world bearing), propagated to x, y.
    let phi = world_from_camera.theta_rad + bearing;
    let (s, c) = phi.sin_cos();
    // d(bearing)/d(u) = -f / (f² + (cx-u)²) = -cos²(b) / f.
    let sigma_b = noise.centre_std_px * cos_b * cos_b / f;
    let sigma_r = range * noise.width_std_px / width_px;
    let mut cov = [[0.0; 2]; 2];
    let jr = [c, s];
    let jb = [-range * s, range * c];
    for i in 0..2 {
        for j in 0..2 {
            cov[i][j] = sigma_r * sigma_r * jr[i] * jr[j] + sigma_b * sigma_b * jb[i] * jb[j];
        }
    }
    // Pose: d(point)/d(x, y, θ) = [I | perp(point - robot)].
    let (dx, dy) = (px - world_from_robot.x_m, py - world_from_robot.y_m);
    let jp = [[1.0, 0.0, -dy], [0.0, 1.0, dx]];
    let pc = &noise.pose_covariance;
    for i in 0..2 {
        for j in 0..2 {
            let mut acc = 0.0;
            for k in 0..3 {
                for l in 0..3 {
                    acc += jp[i][k] * pc[k][l] * jp[j][l];
                }
            }
            cov[i][j] += acc;
        }
    }
    Ok(OoiEstimate {
        position_m: [px, py],
        covariance_m2: cov,
        range_m: range,
        bearing_rad: bearing,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_centred_blob_of_known_width_is_where_the_camera_looks() {
        let k = CameraIntrinsics::from_fov(640, 480, 60f64.to_radians());
        // Object 0.5 m wide at 4 m straight ahead: 0.5 * f / 4 pixels wide.
        let w = 0.5 * k.focal_px / 4.0;
        let e = Ellipse {
            centre: [320.0, 260.0],
            semi_major: w / 2.0,
            semi_minor: w / 4.0,
            angle_rad: 0.0,
        };
        let robot = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let mount = Pose2::new(0.2, 0.0, 0.0);
        let noise = LocateNoise::from_pixel_noise(0.5, 48);
        let est = locate(&e, &k, &mount, 0.5, &robot, &noise).unwrap();
        assert!((est.position_m[0] - 1.0).abs() < 1e-9, "{est:?}");
        assert!((est.position_m[1] - 6.2).abs() < 1e-9, "{est:?}");
        // Facing +y: range uncertainty along y, bearing uncertainty along x (smaller).
        assert!(est.covariance_m2[1][1] > est.covariance_m2[0][0]);
        assert!(est.covariance_m2[0][1].abs() < 1e-12);
        // A blob left of centre is to the robot's left (−x when facing +y).
        let left = Ellipse {
            centre: [200.0, 260.0],
            ..e
        };
        let est = locate(&left, &k, &mount, 0.5, &robot, &noise).unwrap();
        assert!(est.position_m[0] < 1.0 && est.bearing_rad > 0.0);
        assert!(locate(&e, &k, &mount, 0.0, &robot, &noise).is_err());
    }
}
