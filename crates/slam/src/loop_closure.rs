//! Loop closure: which (node, finished sub-map) pairs are matched, the matching itself
//! (branch and bound, then refinement on the interpolated sub-map) and acceptance.

use crate::likelihood::ProbabilityView;
use crate::matching::branch_and_bound::{PrecomputedGrids, SearchWindow};
use crate::matching::refine;
use crate::options::LoopClosureOptions;
use crate::pose::Pose2;
use crate::submap::Submap;
use std::sync::Arc;

/// A finished sub-map prepared for loop-closure matching.
#[derive(Debug, Clone)]
pub struct SubmapMatcher {
    pub submap: Arc<Submap>,
    grids: PrecomputedGrids,
}

impl SubmapMatcher {
    #[must_use]
    pub fn new(submap: Arc<Submap>, options: &LoopClosureOptions) -> Self {
        let grids = PrecomputedGrids::new(
            &submap.grid,
            options.branch_and_bound_depth,
            options.unknown_probability,
        );
        Self { submap, grids }
    }

    /// Heap bytes of the precomputed grids.
    #[must_use]
    pub fn memory_bytes(&self) -> usize {
        self.grids.memory_bytes()
    }

    /// Matches scan points (robot frame) near `initial_submap_from_robot` in the options'
    /// base `search_window`, accepted at `min_score`.
    #[must_use]
    pub fn match_local(
        &self,
        initial_submap_from_robot: &Pose2,
        points_robot_m: &[[f32; 2]],
        options: &LoopClosureOptions,
    ) -> Option<LoopClosureMatch> {
        self.match_in_window(
            initial_submap_from_robot,
            points_robot_m,
            &options.search_window,
            options.min_score,
            options,
        )
    }

    /// Matches scan points in an explicit window, accepted at `min_score` (the window and
    /// the score follow the pair's uncertainty, see [`search_window_for`]).
    #[must_use]
    pub fn match_in_window(
        &self,
        initial_submap_from_robot: &Pose2,
        points_robot_m: &[[f32; 2]],
        window: &SearchWindow,
        min_score: f64,
        options: &LoopClosureOptions,
    ) -> Option<LoopClosureMatch> {
        let coarse = self.grids.match_in_window(
            initial_submap_from_robot,
            points_robot_m,
            window,
            min_score,
        )?;
        self.refine(
            coarse.grid_from_robot,
            coarse.score,
            points_robot_m,
            options,
        )
    }

    /// Matches scan points anywhere in the sub-map at any heading (unknown relative pose,
    /// e.g. between robots).
    #[must_use]
    pub fn match_full(
        &self,
        points_robot_m: &[[f32; 2]],
        options: &LoopClosureOptions,
    ) -> Option<LoopClosureMatch> {
        let coarse = self.grids.match_full(points_robot_m, options.min_score)?;
        self.refine(
            coarse.grid_from_robot,
            coarse.score,
            points_robot_m,
            options,
        )
    }

    fn refine(
        &self,
        start: Pose2,
        score: f64,
        points_robot_m: &[[f32; 2]],
        options: &LoopClosureOptions,
    ) -> Option<LoopClosureMatch> {
        let view = ProbabilityView::new(&self.submap.grid, options.unknown_probability);
        let refined = refine::refine(&view, &start, &start, points_robot_m, &options.refine);
        // Refinement moves by a fraction of the B&B's cell/angle step; a large jump means it
        // slid off the basin: keep the B&B pose.
        let jump = start.between(&refined.grid_from_robot);
        let res = self.grids.resolution_m();
        let pose = if jump.translation_norm_m() <= 2.0 * res && jump.theta_rad.abs() <= 0.05 {
            refined.grid_from_robot
        } else {
            start
        };
        Some(LoopClosureMatch {
            submap_from_robot: pose,
            score,
            refined_score: refined.mean_probability,
        })
    }
}

/// The search window, the extra candidate distance (m) and the acceptance score for a
/// node and a sub-map `graph_distance_m` apart along the pose graph (see
/// [`crate::pose_graph::distance`]): the base window grows linearly with the distance up
/// to `max_search_window`; a window wider than the base needs `wide_min_score`.
#[must_use]
pub fn search_window_for(
    graph_distance_m: f64,
    options: &LoopClosureOptions,
) -> (SearchWindow, f64, f64) {
    let (base, growth, cap) = (
        &options.search_window,
        &options.search_window_growth_per_m,
        &options.max_search_window,
    );
    let d = if graph_distance_m.is_finite() {
        graph_distance_m.max(0.0)
    } else {
        f64::MAX
    };
    let grow = |b: f64, g: f64, c: f64| (b + g * d).min(c.max(b));
    let window = SearchWindow {
        linear_m: grow(base.linear_m, growth.linear_m, cap.linear_m),
        angular_rad: grow(base.angular_rad, growth.angular_rad, cap.angular_rad),
    };
    let extra_distance_m = window.linear_m - base.linear_m;
    let wide =
        window.linear_m > base.linear_m + 1e-9 || window.angular_rad > base.angular_rad + 1e-9;
    let min_score = if wide {
        options.wide_min_score.max(options.min_score)
    } else {
        options.min_score
    };
    (window, extra_distance_m, min_score)
}

/// An accepted match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopClosureMatch {
    pub submap_from_robot: Pose2,
    /// Branch-and-bound score (mean cell probability, 0..1).
    pub score: f64,
    /// Mean interpolated probability after refinement.
    pub refined_score: f64,
}

/// Deterministic sampler that lets through a fixed fraction of pulses (cartographer's
/// `FixedRatioSampler`): the i-th pulse passes when passing keeps the ratio ≤ `ratio`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FixedRatioSampler {
    ratio: f64,
    pulses: u64,
    samples: u64,
}

impl FixedRatioSampler {
    #[must_use]
    pub fn new(ratio: f64) -> Self {
        Self {
            ratio: ratio.clamp(0.0, 1.0),
            pulses: 0,
            samples: 0,
        }
    }

    /// Counts a pulse; true when it is sampled.
    pub fn pulse(&mut self) -> bool {
        self.pulses += 1;
        if (self.samples as f64) / (self.pulses as f64) < self.ratio {
            self.samples += 1;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_grows_with_graph_distance_and_is_capped() {
        let o = LoopClosureOptions {
            search_window_growth_per_m: SearchWindow {
                linear_m: 0.05,
                angular_rad: 0.005,
            },
            ..LoopClosureOptions::default()
        };
        let (w0, extra0, s0) = search_window_for(0.0, &o);
        assert_eq!(w0, o.search_window);
        assert_eq!((extra0, s0), (0.0, o.min_score));
        let (w1, extra1, s1) = search_window_for(20.0, &o);
        assert!(w1.linear_m > w0.linear_m && w1.angular_rad > w0.angular_rad);
        assert!((extra1 - (w1.linear_m - w0.linear_m)).abs() < 1e-12);
        assert_eq!(s1, o.wide_min_score);
        let (w2, _, _) = search_window_for(f64::INFINITY, &o);
        assert_eq!(w2, o.max_search_window);
    }

    #[test]
    fn sampler_keeps_its_ratio() {
        let mut s = FixedRatioSampler::new(0.3);
        let taken = (0..1000).filter(|_| s.pulse()).count();
        assert!((299..=301).contains(&taken), "{taken}");
        let mut none = FixedRatioSampler::new(0.0);
        assert!(!(0..10).any(|_| none.pulse()));
        let mut all = FixedRatioSampler::new(1.0);
        assert!((0..10).all(|_| all.pulse()));
    }
}
