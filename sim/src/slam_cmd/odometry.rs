//! The odometry-only baseline: the trajectory is the raw odometry interpolated at each scan
//! stamp. It validates readers and metric (raw odometry has a known score) and is the
//! reference any SLAM result must beat.

use meshslam_slam::{OdometryInput, Pose2, normalize_angle};

/// Interpolates `odom_from_robot` at `stamp_ns`: linear in x, y and along the shortest arc
/// in θ between the bracketing readings; held constant before the first and after the last.
/// `odometry` must be sorted by stamp. `None` when there is no odometry at all.
#[must_use]
pub fn interpolate(odometry: &[OdometryInput], stamp_ns: u64) -> Option<Pose2> {
    let i = odometry.partition_point(|o| o.stamp_ns <= stamp_ns);
    match (
        i.checked_sub(1).and_then(|k| odometry.get(k)),
        odometry.get(i),
    ) {
        (Some(a), Some(b)) if b.stamp_ns > a.stamp_ns => {
            let f = (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
            let (pa, pb) = (a.odom_from_robot, b.odom_from_robot);
            Some(Pose2::new(
                pa.x_m + f * (pb.x_m - pa.x_m),
                pa.y_m + f * (pb.y_m - pa.y_m),
                pa.theta_rad + f * normalize_angle(pb.theta_rad - pa.theta_rad),
            ))
        }
        (Some(a), _) => Some(a.odom_from_robot),
        (None, Some(b)) => Some(b.odom_from_robot),
        (None, None) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odom(stamp_ns: u64, x: f64, th: f64) -> OdometryInput {
        OdometryInput {
            stamp_ns,
            odom_from_robot: Pose2::new(x, 0.0, th),
        }
    }

    #[test]
    fn interpolates_linearly_and_across_the_angle_wrap() {
        let o = [odom(100, 0.0, 3.0), odom(200, 1.0, -3.0)];
        let p = interpolate(&o, 150).unwrap();
        assert!((p.x_m - 0.5).abs() < 1e-12);
        // Halfway along the short arc from 3.0 to -3.0 (through π), not through 0.
        assert!(
            (p.theta_rad.abs() - std::f64::consts::PI).abs() < 1e-9,
            "{p:?}"
        );
        assert_eq!(interpolate(&o, 50).unwrap(), o[0].odom_from_robot);
        assert_eq!(interpolate(&o, 250).unwrap(), o[1].odom_from_robot);
        assert_eq!(interpolate(&o, 200).unwrap(), o[1].odom_from_robot);
        assert!(interpolate(&[], 1).is_none());
    }
}
