//! The merge checked against the single-robot run over the whole log (`audit.json`).
//!
//! The datasets give relations, not poses, so no inter-robot constraint can be checked
//! against ground truth directly. The single-robot run over the whole log scores within a
//! few centimetres on the relations, so it serves as the reference: each segment's
//! trajectory is fitted rigidly onto the single run's poses at the same scans
//! (`single_from_robot`), the fit's residual says how well the segment mapped on its own,
//! and every inter-robot match is compared with the relative pose the two fits imply.
//! An accepted match far from it is a false (or badly refined) match that the consistency
//! check let through; a rejected match close to it is a true one it lost.

use std::collections::BTreeMap;

use meshslam_slam::merge::{InterConstraint, InterStatus, RobotId, SubmapKey};
use meshslam_slam::{Pose2, normalize_angle};
use serde::Serialize;

use crate::metrics::ate::{AteStats, ate, best_fit_se2};

/// A match farther than this from the reference counts as wrong.
pub const WRONG_TRANSLATION_M: f64 = 0.3;
pub const WRONG_ROTATION_RAD: f64 = 0.05;

/// One segment against the single run.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentAudit {
    pub robot: u32,
    /// `single_from_robot` (x, y, θ): the rigid fit of the segment onto the single run.
    pub single_from_robot: [f64; 3],
    /// Position residual of that fit (the segment's own shape against the single run's).
    pub fit: AteStats,
    /// Where the merge put the robot, against the fit: the same rigid transform expressed
    /// in the merge's global frame (robot 0's fit defines it); None when not connected.
    pub alignment_error_m: Option<f64>,
    pub alignment_error_deg: Option<f64>,
}

/// One inter-robot match against the reference.
#[derive(Debug, Clone, Serialize)]
pub struct MatchAudit {
    pub id: String,
    pub status: String,
    pub score: f64,
    pub reverse_score: f64,
    pub error_m: f64,
    pub error_deg: f64,
}

/// Counts by status and verdict.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MatchCounts {
    pub accepted_right: usize,
    pub accepted_wrong: usize,
    pub rejected_right: usize,
    pub rejected_wrong: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct MergeAudit {
    pub wrong_translation_m: f64,
    pub wrong_rotation_deg: f64,
    pub segments: Vec<SegmentAudit>,
    pub counts: MatchCounts,
    /// Median translational error of the accepted matches that are right, m.
    pub accepted_right_median_error_m: Option<f64>,
    pub matches: Vec<MatchAudit>,
}

/// A segment's inputs to the audit.
pub struct SegmentInput<'a> {
    pub robot: RobotId,
    /// Index of the segment's first scan in the whole log (its scans follow in order).
    pub first_scan: usize,
    pub trajectory: &'a [Pose2],
    /// `robot_from_submap` of every finished sub-map.
    pub robot_from_submap: BTreeMap<u32, Pose2>,
}

fn pose_error(a: &Pose2, b: &Pose2) -> (f64, f64) {
    let d = a.between(b);
    (d.translation_norm_m(), normalize_angle(d.theta_rad).abs())
}

/// Builds the audit. `single` is the single run's pose of every scan of the log;
/// `world_from_robot` is the merge's placement of each connected robot.
#[must_use]
pub fn audit(
    single: &[Pose2],
    segments: &[SegmentInput<'_>],
    matches: &[InterConstraint],
    world_from_robot: &BTreeMap<RobotId, Pose2>,
) -> MergeAudit {
    let mut fits: BTreeMap<RobotId, Pose2> = BTreeMap::new();
    let mut out_segments = Vec::new();
    for s in segments {
        let pairs: Vec<(Pose2, Pose2)> = s
            .trajectory
            .iter()
            .enumerate()
            .filter_map(|(i, p)| single.get(s.first_scan + i).map(|t| (*p, *t)))
            .collect();
        let Some(fit) = best_fit_se2(&pairs) else {
            continue;
        };
        let Some(stats) = ate(&pairs, &fit) else {
            continue;
        };
        // The fits' headings come from positions only; give each the mean heading offset.
        let heading = mean_heading_offset(&pairs, &fit);
        let fit = Pose2::new(fit.x_m, fit.y_m, fit.theta_rad + heading);
        fits.insert(s.robot, fit);
        out_segments.push(SegmentAudit {
            robot: s.robot.0,
            single_from_robot: [fit.x_m, fit.y_m, fit.theta_rad],
            fit: stats,
            alignment_error_m: None,
            alignment_error_deg: None,
        });
    }
    // Alignment: world (robot 0's frame through the merge) against the reference.
    if let (Some(fit0), Some(world0)) = (fits.get(&RobotId(0)), world_from_robot.get(&RobotId(0))) {
        // world_from_single takes the single run into the merge's global frame.
        let world_from_single = *world0 * fit0.inverse();
        for seg in &mut out_segments {
            let robot = RobotId(seg.robot);
            if let (Some(fit), Some(world)) = (fits.get(&robot), world_from_robot.get(&robot)) {
                let expected = world_from_single * *fit;
                let (m, r) = pose_error(&expected, world);
                seg.alignment_error_m = Some(m);
                seg.alignment_error_deg = Some(r.to_degrees());
            }
        }
    }
    let pose_in_single = |key: &SubmapKey| -> Option<Pose2> {
        let fit = fits.get(&key.robot)?;
        let seg = segments.iter().find(|s| s.robot == key.robot)?;
        seg.robot_from_submap.get(&key.index.0).map(|p| *fit * *p)
    };
    let mut counts = MatchCounts::default();
    let mut right_errors = Vec::new();
    let mut out_matches = Vec::new();
    for m in matches {
        let (Some(a), Some(b)) = (pose_in_single(&m.id.a), pose_in_single(&m.id.b)) else {
            continue;
        };
        let reference = a.between(&b);
        let (error_m, error_rad) = pose_error(&reference, &m.a_from_b);
        let wrong = error_m > WRONG_TRANSLATION_M || error_rad > WRONG_ROTATION_RAD;
        let accepted = m.status == InterStatus::Accepted;
        match (accepted, wrong) {
            (true, false) => {
                counts.accepted_right += 1;
                right_errors.push(error_m);
            }
            (true, true) => counts.accepted_wrong += 1,
            (false, false) => counts.rejected_right += 1,
            (false, true) => counts.rejected_wrong += 1,
        }
        out_matches.push(MatchAudit {
            id: m.id.to_string(),
            status: format!("{:?}", m.status),
            score: m.score,
            reverse_score: m.reverse_score,
            error_m,
            error_deg: error_rad.to_degrees(),
        });
    }
    right_errors.sort_by(f64::total_cmp);
    MergeAudit {
        wrong_translation_m: WRONG_TRANSLATION_M,
        wrong_rotation_deg: WRONG_ROTATION_RAD.to_degrees(),
        segments: out_segments,
        counts,
        accepted_right_median_error_m: right_errors.get(right_errors.len() / 2).copied(),
        matches: out_matches,
    }
}

/// Mean of the heading differences `truth − fit · estimate` (circular mean).
fn mean_heading_offset(pairs: &[(Pose2, Pose2)], fit: &Pose2) -> f64 {
    let (mut s, mut c) = (0.0, 0.0);
    for (e, t) in pairs {
        let d = normalize_angle(t.theta_rad - (fit.theta_rad + e.theta_rad));
        s += d.sin();
        c += d.cos();
    }
    s.atan2(c)
}
