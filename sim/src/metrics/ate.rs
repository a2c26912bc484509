//! Absolute trajectory error (origin paper Eq. 30): `ATE = sqrt(1/N Σ (x_i-x̂_i)² + (y_i-ŷ_i)²)`
//! over estimated poses matched in time with ground truth, plus the landmark map error.
//!
//! Ground truth is interpolated linearly (angle along the shortest arc) at each estimated
//! stamp; stamps outside the ground truth, or in a gap between two ground-truth samples
//! longer than `max_gap_ns`, are not evaluated (MR.CLAM robot 1 has ground truth for only
//! part of the run).
//!
//! Two frame conventions are reported:
//! - *start-aligned*: the estimate is already in the ground-truth frame because the run was
//!   started at the ground-truth pose of its first stamp; no further transform;
//! - *best-fit*: the SE(2) transform minimising the squared position error (closed-form 2D
//!   Horn/Umeyama without scale) is applied first. That is the usual convention when the
//!   start pose is not given to the estimator.

use meshslam_slam::{Pose2, normalize_angle};
use serde::Serialize;

/// A timed pose, in whatever frame the caller states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    pub stamp_ns: u64,
    pub pose: Pose2,
}

/// Summary of position errors (and heading errors, for information).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AteStats {
    /// Eq. 30.
    pub rmse_m: f64,
    pub mean_m: f64,
    pub max_m: f64,
    pub heading_rmse_deg: f64,
    pub matched: usize,
}

/// Ground truth at `stamp_ns`, or `None` outside it / across a gap longer than `max_gap_ns`.
#[must_use]
pub fn interpolate(truth: &[StampedPose], stamp_ns: u64, max_gap_ns: u64) -> Option<Pose2> {
    let i = truth.partition_point(|p| p.stamp_ns < stamp_ns);
    let after = truth.get(i)?;
    if after.stamp_ns == stamp_ns {
        return Some(after.pose);
    }
    let before = truth.get(i.checked_sub(1)?)?;
    let gap = after.stamp_ns - before.stamp_ns;
    if gap > max_gap_ns {
        return None;
    }
    let f = (stamp_ns - before.stamp_ns) as f64 / gap as f64;
    let (a, b) = (before.pose, after.pose);
    Some(Pose2::new(
        a.x_m + f * (b.x_m - a.x_m),
        a.y_m + f * (b.y_m - a.y_m),
        a.theta_rad + f * normalize_angle(b.theta_rad - a.theta_rad),
    ))
}

/// Pairs `(estimate, truth)` at every estimated stamp where truth is available.
#[must_use]
pub fn match_in_time(
    estimate: &[StampedPose],
    truth: &[StampedPose],
    max_gap_ns: u64,
) -> Vec<(Pose2, Pose2)> {
    estimate
        .iter()
        .filter_map(|e| interpolate(truth, e.stamp_ns, max_gap_ns).map(|t| (e.pose, t)))
        .collect()
}

/// The `truth_from_estimate` rigid transform minimising Σ |t_i - T e_i|² over positions.
/// `None` with fewer than two pairs.
#[must_use]
pub fn best_fit_se2(pairs: &[(Pose2, Pose2)]) -> Option<Pose2> {
    if pairs.len() < 2 {
        return None;
    }
    let n = pairs.len() as f64;
    let (mut ex, mut ey, mut tx, mut ty) = (0.0, 0.0, 0.0, 0.0);
    for (e, t) in pairs {
        ex += e.x_m;
        ey += e.y_m;
        tx += t.x_m;
        ty += t.y_m;
    }
    let (ex, ey, tx, ty) = (ex / n, ey / n, tx / n, ty / n);
    let (mut dot, mut cross) = (0.0, 0.0);
    for (e, t) in pairs {
        let (a, b) = (e.x_m - ex, e.y_m - ey);
        let (c, d) = (t.x_m - tx, t.y_m - ty);
        dot += a * c + b * d;
        cross += a * d - b * c;
    }
    let theta = cross.atan2(dot);
    let (s, c) = theta.sin_cos();
    Some(Pose2::new(
        tx - (c * ex - s * ey),
        ty - (s * ex + c * ey),
        theta,
    ))
}

/// Error statistics of `pairs` after mapping each estimate by `truth_from_estimate`.
/// `None` for no pairs.
#[must_use]
pub fn ate(pairs: &[(Pose2, Pose2)], truth_from_estimate: &Pose2) -> Option<AteStats> {
    if pairs.is_empty() {
        return None;
    }
    let (mut sum_sq, mut sum, mut max, mut heading_sq) = (0.0, 0.0, 0.0f64, 0.0);
    for (e, t) in pairs {
        let e = *truth_from_estimate * *e;
        let d = (e.x_m - t.x_m).hypot(e.y_m - t.y_m);
        sum_sq += d * d;
        sum += d;
        max = max.max(d);
        let dh = normalize_angle(e.theta_rad - t.theta_rad).to_degrees();
        heading_sq += dh * dh;
    }
    let n = pairs.len() as f64;
    Some(AteStats {
        rmse_m: (sum_sq / n).sqrt(),
        mean_m: sum / n,
        max_m: max,
        heading_rmse_deg: (heading_sq / n).sqrt(),
        matched: pairs.len(),
    })
}

/// Start-aligned and best-fit ATE of one trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AteReport {
    pub start_aligned: AteStats,
    pub best_fit: AteStats,
    /// The best-fit `truth_from_estimate` as (x m, y m, θ rad).
    pub best_fit_transform: [f64; 3],
}

/// `None` when fewer than two stamps match ground truth.
#[must_use]
pub fn ate_report(
    estimate: &[StampedPose],
    truth: &[StampedPose],
    max_gap_ns: u64,
) -> Option<AteReport> {
    let pairs = match_in_time(estimate, truth, max_gap_ns);
    let fit = best_fit_se2(&pairs)?;
    Some(AteReport {
        start_aligned: ate(&pairs, &Pose2::IDENTITY)?,
        best_fit: ate(&pairs, &fit)?,
        best_fit_transform: [fit.x_m, fit.y_m, fit.theta_rad],
    })
}

/// RMSE, mean and max of landmark position errors after `truth_from_estimate`, over the
/// ids present in both lists.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LandmarkErrorStats {
    pub rmse_m: f64,
    pub mean_m: f64,
    pub max_m: f64,
    pub matched: usize,
}

#[must_use]
pub fn landmark_error(
    estimate: &[(u32, [f64; 2])],
    truth: &[(u32, [f64; 2])],
    truth_from_estimate: &Pose2,
) -> Option<LandmarkErrorStats> {
    let mut errors = Vec::new();
    for (id, e) in estimate {
        if let Some((_, t)) = truth.iter().find(|(tid, _)| tid == id) {
            let (x, y) = truth_from_estimate.transform_point(e[0], e[1]);
            errors.push((x - t[0]).hypot(y - t[1]));
        }
    }
    if errors.is_empty() {
        return None;
    }
    let n = errors.len() as f64;
    Some(LandmarkErrorStats {
        rmse_m: (errors.iter().map(|d| d * d).sum::<f64>() / n).sqrt(),
        mean_m: errors.iter().sum::<f64>() / n,
        max_m: errors.iter().copied().fold(0.0, f64::max),
        matched: errors.len(),
    })
}

/// One robot under the common fit of [`common_fit`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CommonFitRobot {
    pub name: String,
    pub ate: AteStats,
    /// Position error of the robot's last evaluated pose.
    pub end_error_m: f64,
}

/// Several robots' trajectories in one shared estimate frame (the global map's) scored
/// with ONE rigid transform for all of them: what "every robot in the global frame within
/// x m of ground truth" means. A per-robot best fit would hide a wrong inter-robot
/// alignment; this does not.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CommonFitReport {
    /// `truth_from_estimate` as (x m, y m, θ rad).
    pub transform: [f64; 3],
    pub robots: Vec<CommonFitRobot>,
    /// Largest `end_error_m` over the robots.
    pub worst_end_error_m: f64,
}

/// `runs`: (name, estimate in the shared frame, that robot's ground truth). Robots with
/// fewer than two matched stamps are left out; `None` when no transform can be fitted.
#[must_use]
pub fn common_fit(
    runs: &[(String, Vec<StampedPose>, &[StampedPose])],
    max_gap_ns: u64,
) -> Option<CommonFitReport> {
    let matched: Vec<(&str, Vec<(Pose2, Pose2)>)> = runs
        .iter()
        .map(|(name, est, truth)| (name.as_str(), match_in_time(est, truth, max_gap_ns)))
        .filter(|(_, pairs)| pairs.len() >= 2)
        .collect();
    let all: Vec<(Pose2, Pose2)> = matched
        .iter()
        .flat_map(|(_, p)| p.iter().copied())
        .collect();
    let fit = best_fit_se2(&all)?;
    let mut robots = Vec::new();
    for (name, pairs) in &matched {
        let ate = ate(pairs, &fit)?;
        let (e, t) = pairs[pairs.len() - 1];
        let e = fit * e;
        robots.push(CommonFitRobot {
            name: (*name).to_owned(),
            ate,
            end_error_m: (e.x_m - t.x_m).hypot(e.y_m - t.y_m),
        });
    }
    let worst_end_error_m = robots.iter().map(|r| r.end_error_m).fold(0.0, f64::max);
    Some(CommonFitReport {
        transform: [fit.x_m, fit.y_m, fit.theta_rad],
        robots,
        worst_end_error_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sp(stamp_ns: u64, x: f64, y: f64, t: f64) -> StampedPose {
        StampedPose {
            stamp_ns,
            pose: Pose2::new(x, y, t),
        }
    }

    #[test]
    fn hand_computed_ate() {
        let truth = [
            sp(0, 0.0, 0.0, 0.0),
            sp(10, 10.0, 0.0, 0.0),
            sp(20, 10.0, 10.0, 0.0),
        ];
        // At t=5 truth is (5, 0); at t=15 (10, 5); t=30 is past the truth: not matched.
        let est = [
            sp(5, 5.0, 3.0, 0.0),
            sp(15, 14.0, 5.0, 0.0),
            sp(30, 0.0, 0.0, 0.0),
        ];
        let pairs = match_in_time(&est, &truth, 100);
        assert_eq!(pairs.len(), 2);
        let a = ate(&pairs, &Pose2::IDENTITY).unwrap();
        // errors 3 and 4: RMSE sqrt((9 + 16) / 2), mean 3.5, max 4.
        assert!((a.rmse_m - 12.5f64.sqrt()).abs() < 1e-12);
        assert!((a.mean_m - 3.5).abs() < 1e-12 && (a.max_m - 4.0).abs() < 1e-12);
        assert_eq!(a.matched, 2);
    }

    #[test]
    fn gaps_are_not_interpolated_and_angles_take_the_short_arc() {
        let truth = [
            sp(0, 0.0, 0.0, 3.0),
            sp(10, 0.0, 0.0, -3.0),
            sp(1000, 1.0, 0.0, 0.0),
        ];
        let mid = interpolate(&truth, 5, 100).unwrap();
        assert!(
            (mid.theta_rad.abs() - std::f64::consts::PI).abs() < 1e-9,
            "{mid:?}"
        );
        assert!(interpolate(&truth, 500, 100).is_none());
        assert!(interpolate(&truth, 1000, 100).is_some());
    }

    #[test]
    fn best_fit_recovers_a_rigid_motion() {
        let t = Pose2::new(2.0, -1.0, 0.8);
        let truth: Vec<Pose2> = (0..20)
            .map(|i| Pose2::new(i as f64 * 0.3, (i as f64 * 0.7).sin(), 0.1 * i as f64))
            .collect();
        let pairs: Vec<(Pose2, Pose2)> = truth.iter().map(|g| (t.inverse() * *g, *g)).collect();
        let fit = best_fit_se2(&pairs).unwrap();
        assert!(
            (fit.x_m - 2.0).abs() < 1e-9
                && (fit.y_m + 1.0).abs() < 1e-9
                && (fit.theta_rad - 0.8).abs() < 1e-9
        );
        let a = ate(&pairs, &fit).unwrap();
        assert!(a.rmse_m < 1e-9 && a.heading_rmse_deg < 1e-6);
        assert!(ate(&pairs, &Pose2::IDENTITY).unwrap().rmse_m > 1.0);
    }

    #[test]
    fn landmark_error_matches_ids() {
        let est = [(6, [1.0, 1.0]), (7, [0.0, 3.0]), (99, [5.0, 5.0])];
        let truth = [(6, [1.0, 2.0]), (7, [0.0, 0.0])];
        let e = landmark_error(&est, &truth, &Pose2::IDENTITY).unwrap();
        assert_eq!(e.matched, 2);
        assert!((e.rmse_m - 5.0f64.sqrt()).abs() < 1e-12 && (e.max_m - 3.0).abs() < 1e-12);
    }

    #[test]
    fn common_fit_exposes_a_misaligned_robot() {
        // Two robots in one estimate frame that is the truth frame rotated by 90° and
        // shifted; robot b is additionally placed 1 m off (a wrong inter-robot alignment).
        let frame = Pose2::new(2.0, -1.0, std::f64::consts::FRAC_PI_2);
        let truth_a: Vec<StampedPose> = (0..20)
            .map(|i| sp(i, f64::from(i as u32), 0.0, 0.0))
            .collect();
        let truth_b: Vec<StampedPose> = (0..20)
            .map(|i| sp(i, 0.0, f64::from(i as u32), 0.0))
            .collect();
        let to_est = |t: &StampedPose, dx: f64| StampedPose {
            stamp_ns: t.stamp_ns,
            pose: frame.inverse() * Pose2::new(t.pose.x_m + dx, t.pose.y_m, t.pose.theta_rad),
        };
        let est_a: Vec<StampedPose> = truth_a.iter().map(|t| to_est(t, 0.0)).collect();
        let good = common_fit(
            &[
                ("a".into(), est_a.clone(), &truth_a),
                (
                    "b".into(),
                    truth_b.iter().map(|t| to_est(t, 0.0)).collect(),
                    &truth_b,
                ),
            ],
            10,
        )
        .unwrap();
        assert!(good.worst_end_error_m < 1e-9, "{good:?}");
        assert!((good.transform[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        let bad = common_fit(
            &[
                ("a".into(), est_a, &truth_a),
                (
                    "b".into(),
                    truth_b.iter().map(|t| to_est(t, 1.0)).collect(),
                    &truth_b,
                ),
            ],
            10,
        )
        .unwrap();
        // One transform cannot absorb b's offset: the error is shared, ~0.5 m each.
        assert!(bad.worst_end_error_m > 0.4, "{bad:?}");
        assert_eq!(bad.robots.len(), 2);
    }
}
