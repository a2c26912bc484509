//! Scan-to-sub-map matching: correlative search (coarse to fine) for the basin, then
//! local refinement on the interpolated probability grid.

pub mod branch_and_bound;
pub mod correlative;
pub mod refine;

use crate::likelihood::ProbabilityView;
use crate::pose::Pose2;
use serde::{Deserialize, Serialize};

pub use correlative::CorrelativeOptions;
pub use refine::RefineOptions;

/// Options of the local scan matcher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatchingOptions {
    pub correlative: CorrelativeOptions,
    pub refine: RefineOptions,
    /// Probability read for unknown and free cells (see [`crate::likelihood`]).
    pub unknown_probability: f32,
    /// Voxel size thinning the scan's hits before matching (fewer, evenly spread points).
    pub voxel_size_m: f32,
    /// When a match in the correlative window fails, it is tried once more in this wider
    /// window (half-widths; 0 = no second try). Odometry drops out and catches up (mit-csail:
    /// five scans with frozen odometry, then 0.95 m in one step): the prediction is then off
    /// by more than the narrow window, and without a second try every particle loses the map.
    pub recovery_linear_window_m: f64,
    pub recovery_angular_window_rad: f64,
}

impl Default for MatchingOptions {
    fn default() -> Self {
        Self {
            correlative: CorrelativeOptions::default(),
            refine: RefineOptions::default(),
            unknown_probability: 0.1,
            voxel_size_m: 0.05,
            recovery_linear_window_m: 0.3,
            recovery_angular_window_rad: 0.35,
        }
    }
}

impl MatchingOptions {
    /// The same options with the recovery window as the correlative window, if one is set.
    #[must_use]
    pub fn recovery(&self) -> Option<Self> {
        let wider = self.recovery_linear_window_m > self.correlative.linear_window_m
            || self.recovery_angular_window_rad > self.correlative.angular_window_rad;
        wider.then(|| Self {
            correlative: CorrelativeOptions {
                linear_window_m: self
                    .recovery_linear_window_m
                    .max(self.correlative.linear_window_m),
                angular_window_rad: self
                    .recovery_angular_window_rad
                    .max(self.correlative.angular_window_rad),
                ..self.correlative.clone()
            },
            ..self.clone()
        })
    }
}

/// Result of matching a scan against a grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanMatch {
    pub grid_from_robot: Pose2,
    /// Mean cell probability at the correlative optimum (0..1).
    pub correlative_score: f64,
    /// Share of scan points paired with an occupied cell at the refined pose (0..1).
    pub score: f64,
    /// Information (inverse covariance) of the refined pose from the scan alone, (x, y, θ)
    /// in the grid frame.
    pub information: [[f64; 3]; 3],
}

/// Matches `points_robot_m` against the view, searching around `predicted` (grid frame).
/// The refinement's priors pull toward `predicted`.
#[must_use]
pub fn match_scan(
    view: &ProbabilityView<'_>,
    predicted: &Pose2,
    points_robot_m: &[[f32; 2]],
    options: &MatchingOptions,
) -> ScanMatch {
    let coarse = correlative::search(view, predicted, points_robot_m, &options.correlative);
    let refined = refine::refine(
        view,
        &coarse.grid_from_robot,
        predicted,
        points_robot_m,
        &options.refine,
    );
    ScanMatch {
        grid_from_robot: refined.grid_from_robot,
        correlative_score: coarse.score,
        score: refined.inlier_fraction,
        information: refined.information,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::grid::{InsertionModel, OccupancyGrid};
    use crate::scan::RangeScan;

    /// Points on the walls of an L-shaped room with a pillar, seen from `pose`, by ray
    /// casting against the segments.
    pub(crate) fn room_scan(pose: &Pose2) -> RangeScan {
        let walls: [((f64, f64), (f64, f64)); 7] = [
            ((-4.013, -3.031), (5.017, -3.031)),
            ((5.017, -3.031), (5.017, 1.0)),
            ((5.017, 1.0), (2.0, 4.009)),
            ((2.0, 4.009), (-4.013, 4.009)),
            ((-4.013, 4.009), (-4.013, -3.031)),
            ((1.0, 0.512), (1.5, 0.512)),
            ((1.5, 0.512), (1.5, 1.2)),
        ];
        let mut hits = Vec::new();
        for i in 0..360 {
            let a = pose.theta_rad + f64::from(i) * std::f64::consts::PI / 180.0;
            let (dx, dy) = (a.cos(), a.sin());
            let mut best = f64::INFINITY;
            for &((x1, y1), (x2, y2)) in &walls {
                let (ex, ey) = (x2 - x1, y2 - y1);
                let den = dx * ey - dy * ex;
                if den.abs() < 1e-12 {
                    continue;
                }
                let (wx, wy) = (x1 - pose.x_m, y1 - pose.y_m);
                let t = (wx * ey - wy * ex) / den;
                let u = (wx * dy - wy * dx) / den;
                if t > 0.0 && (0.0..=1.0).contains(&u) {
                    best = best.min(t);
                }
            }
            if best.is_finite() {
                let rel = f64::from(i) * std::f64::consts::PI / 180.0;
                hits.push([(best * rel.cos()) as f32, (best * rel.sin()) as f32]);
            }
        }
        RangeScan {
            stamp_ns: 0,
            robot_from_laser: Pose2::IDENTITY,
            hits_robot_m: hits,
            misses_robot_m: vec![],
        }
    }

    #[test]
    fn recovers_a_known_offset() {
        let mut g = OccupancyGrid::new(0.05);
        let model = InsertionModel::default();
        for p in [
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(-1.0, 1.0, 0.5),
            Pose2::new(2.0, -1.0, -0.3),
        ] {
            for _ in 0..3 {
                g.insert_scan(&p, &room_scan(&p), &model);
            }
        }
        let truth = Pose2::new(0.53, -0.21, 0.12);
        let scan = room_scan(&truth);
        let predicted = Pose2::new(0.47, -0.14, 0.07);
        let view = ProbabilityView::new(&g, 0.1);
        let m = match_scan(
            &view,
            &predicted,
            &scan.hits_robot_m,
            &MatchingOptions::default(),
        );
        let e = truth.between(&m.grid_from_robot);
        assert!(
            e.translation_norm_m() < 0.01 && e.theta_rad.abs() < 0.005,
            "error {e:?}"
        );
        assert!(m.score > 0.5, "score {}", m.score);
    }
}
