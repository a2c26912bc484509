//! Rao-Blackwellised particle filter over the active sub-maps: each particle is a pose, a
//! weight, its own copy of the active sub-maps (sharing unchanged tiles with the other
//! particles through the grid's copy-on-write tiles) and its path since the last commit.
//!
//! Proposal (Grisetti, Stachniss & Burgard 2007, "improved proposal"): the scan is matched
//! against the particle's oldest active sub-map around the odometry prediction; the
//! proposal is the Gaussian at the match mode whose information is the scan's (scaled)
//! Gauss-Newton information plus the motion model's. The particle's new pose is drawn from
//! it and its weight multiplied by the Laplace approximation of the normaliser
//! η = ∫ p(z | x, m) p(x | x', u) dx.

use crate::grid::InsertionModel;
use crate::likelihood::{ProbabilityView, endpoint_log_likelihood};
use crate::matching::{MatchingOptions, match_scan, refine::det3, refine::solve3};
use crate::motion::MotionModelOptions;
use crate::pose::Pose2;
use crate::scan::RangeScan;
use crate::submap::{Submap, SubmapIndex};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Particle count, weighting and resampling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParticleFilterOptions {
    pub num_particles: u32,
    /// Resample when N_eff < threshold · N.
    pub resample_threshold: f64,
    /// Exponent applied to the scan likelihood (< 1 flattens it: scan points are not
    /// independent, and a full-strength product makes weights degenerate at once).
    pub likelihood_gain: f64,
    /// Below this share of paired scan points a match is distrusted: the particle follows
    /// the sampled odometry instead.
    pub min_match_score: f64,
    /// Scale of the scan information used for the proposal covariance (1 = the
    /// Gauss-Newton information as is; larger = wider proposal).
    pub proposal_variance_scale: f64,
    /// Multiplies the proposal sample's deviation from the mode (1 = sample the proposal,
    /// 0 = take the mode: deterministic, no diversity beyond map differences).
    pub proposal_sample_scale: f64,
}

impl Default for ParticleFilterOptions {
    fn default() -> Self {
        Self {
            num_particles: 10,
            resample_threshold: 0.5,
            likelihood_gain: 0.1,
            min_match_score: 0.3,
            proposal_variance_scale: 1.0,
            proposal_sample_scale: 1.0,
        }
    }
}

/// One node of a particle's path (a persistent list: resampled copies share their past).
#[derive(Debug)]
pub struct PathNode {
    pub node_index: u32,
    pub local_from_robot: Pose2,
    pub parent: Option<Arc<PathNode>>,
}

impl Drop for PathNode {
    // Iterative, so a long unshared path cannot overflow the stack.
    fn drop(&mut self) {
        let mut next = self.parent.take();
        while let Some(node) = next {
            match Arc::try_unwrap(node) {
                Ok(mut n) => next = n.parent.take(),
                Err(_) => break,
            }
        }
    }
}

/// One hypothesis of the local SLAM.
#[derive(Debug, Clone)]
pub struct Particle {
    pub local_from_robot: Pose2,
    pub log_weight: f64,
    /// Active sub-maps, oldest first.
    pub submaps: Vec<Submap>,
    /// Inserted nodes since the last commit, newest first.
    pub path: Option<Arc<PathNode>>,
    /// Scans that were matched / that fell back to odometry (diagnostics).
    pub matched: u32,
    pub fallbacks: u32,
    /// Scans matched only in the recovery window.
    pub recoveries: u32,
}

impl Particle {
    #[must_use]
    pub fn new(local_from_robot: Pose2) -> Self {
        Self {
            local_from_robot,
            log_weight: 0.0,
            submaps: Vec::new(),
            path: None,
            matched: 0,
            fallbacks: 0,
            recoveries: 0,
        }
    }

    /// The pose this particle gave to node `node_index`, if still on its uncommitted path.
    #[must_use]
    pub fn path_pose(&self, node_index: u32) -> Option<Pose2> {
        let mut cur = self.path.as_deref();
        while let Some(n) = cur {
            if n.node_index == node_index {
                return Some(n.local_from_robot);
            }
            if n.node_index < node_index {
                return None;
            }
            cur = n.parent.as_deref();
        }
        None
    }
}

/// What one filter step needs besides the particle.
#[derive(Debug)]
pub struct StepInput<'a> {
    pub node_index: u32,
    /// Odometry increment since the previous processed scan (robot frame).
    pub delta: Pose2,
    pub scan: &'a RangeScan,
    pub match_points: &'a [[f32; 2]],
    /// A sub-map to start (anchored at the new pose) before inserting.
    pub new_submap: Option<SubmapIndex>,
    pub resolution_m: f64,
    pub max_extent_cells: u32,
    pub motion: &'a MotionModelOptions,
    pub matching: &'a MatchingOptions,
    /// `matching` with the recovery window (see [`MatchingOptions::recovery`]).
    pub recovery: Option<&'a MatchingOptions>,
    pub insertion: &'a InsertionModel,
    pub filter: &'a ParticleFilterOptions,
}

/// Minimum number of matching points for a scan to be matched at all.
pub const MIN_MATCH_POINTS: usize = 10;

impl Particle {
    /// Moves, matches, re-weights and inserts the scan (one filter step).
    pub fn step(&mut self, input: &StepInput<'_>, rng: &mut impl Rng) {
        let predicted = self.local_from_robot.compose(&input.delta);
        let mut new_pose = None;
        if let Some(target) = self.submaps.first()
            && input.match_points.len() >= MIN_MATCH_POINTS
        {
            let view = ProbabilityView::new(&target.grid, input.matching.unknown_probability);
            let submap_from_local = target.local_from_submap.inverse();
            let predicted_in_submap = submap_from_local.compose(&predicted);
            let mut m = match_scan(
                &view,
                &predicted_in_submap,
                input.match_points,
                input.matching,
            );
            if m.score < input.filter.min_match_score
                && let Some(wide) = input.recovery
            {
                let second = match_scan(&view, &predicted_in_submap, input.match_points, wide);
                if second.score >= input.filter.min_match_score {
                    self.recoveries += 1;
                    m = second;
                }
            }
            if m.score >= input.filter.min_match_score {
                let mode_in_submap = m.grid_from_robot;
                // Proposal covariance: (I/c + Σ_motion⁻¹)⁻¹, in the sub-map frame.
                let (st, sr) = input.motion.sigmas(&input.delta);
                let c = input.filter.proposal_variance_scale.max(1e-9);
                let mut info = m.information;
                for row in &mut info {
                    for v in row.iter_mut() {
                        *v /= c;
                    }
                }
                info[0][0] += 1.0 / (st * st);
                info[1][1] += 1.0 / (st * st);
                info[2][2] += 1.0 / (sr * sr);
                let sampled = sample_gaussian(
                    &mode_in_submap,
                    &info,
                    input.filter.proposal_sample_scale,
                    rng,
                );
                let ll = scan_log_likelihood(target, &mode_in_submap, input);
                let mode_local = target.local_from_submap.compose(&mode_in_submap);
                let log_det_cov = -det3(&info).max(1e-300).ln();
                self.log_weight += input.filter.likelihood_gain * ll
                    + input
                        .motion
                        .log_density(&input.delta, &predicted, &mode_local)
                    + 0.5 * log_det_cov;
                tracing::trace!(
                    node = input.node_index,
                    predicted_theta_rad = predicted_in_submap.theta_rad,
                    mode_theta_rad = mode_in_submap.theta_rad,
                    dx_m = mode_in_submap.x_m - predicted_in_submap.x_m,
                    dy_m = mode_in_submap.y_m - predicted_in_submap.y_m,
                    score = m.score,
                    correlative_score = m.correlative_score,
                    ll,
                    "particle matched"
                );
                new_pose = Some(target.local_from_submap.compose(&sampled));
                self.matched += 1;
            }
        }
        let pose = match new_pose {
            Some(p) => p,
            None => self.fallback_step(input, rng),
        };
        self.local_from_robot = pose;
        if let Some(id) = input.new_submap {
            self.submaps.push(Submap::new(
                id,
                pose,
                input.resolution_m,
                input.max_extent_cells,
            ));
        }
        for submap in &mut self.submaps {
            submap.insert_scan(&pose, input.scan, input.insertion);
        }
        self.path = Some(Arc::new(PathNode {
            node_index: input.node_index,
            local_from_robot: pose,
            parent: self.path.take(),
        }));
    }

    /// The scan was not matched (too few points, or a match below `min_match_score`): the
    /// particle follows a draw from the motion model, and, when there was a map to match,
    /// is weighted by the scan's likelihood there. The proposal was the motion model, so
    /// the importance weight is p(z | x) at the draw; `½·log|Σ_motion|` puts it on the
    /// matched branch's scale (that branch's Laplace estimate of ∫ p(z|x) p(x|x') dx
    /// leaves out the same −½·log|Σ_motion|). Without this term a particle that lost
    /// the map kept its weight while every matched one paid for its scan, so lost
    /// particles won the resampling (mit-csail seeds 1 and 2 failed that way).
    fn fallback_step(&mut self, input: &StepInput<'_>, rng: &mut impl Rng) -> Pose2 {
        let pose = self
            .local_from_robot
            .compose(&input.motion.sample(&input.delta, rng));
        let Some(target) = self.submaps.first() else {
            return pose;
        };
        self.fallbacks += 1;
        if input.match_points.len() >= MIN_MATCH_POINTS {
            let submap_from_robot = target.local_from_submap.inverse().compose(&pose);
            let ll = scan_log_likelihood(target, &submap_from_robot, input);
            let (st, sr) = input.motion.sigmas(&input.delta);
            let log_det_motion = (st.powi(4) * sr * sr).max(1e-300).ln();
            self.log_weight += input.filter.likelihood_gain * ll + 0.5 * log_det_motion;
            tracing::trace!(
                node = input.node_index,
                ll,
                "particle fell back to odometry"
            );
        }
        pose
    }
}

/// The endpoint log-likelihood of the step's matching points at `submap_from_robot`.
fn scan_log_likelihood(target: &Submap, submap_from_robot: &Pose2, input: &StepInput<'_>) -> f64 {
    endpoint_log_likelihood(
        &target.grid,
        input
            .match_points
            .iter()
            .map(|p| submap_from_robot.transform_point(f64::from(p[0]), f64::from(p[1]))),
        input.matching.refine.point_sigma_m,
        input.matching.refine.correspondence_radius_cells,
    )
}

/// Draws from N(mean, scale² · info⁻¹) (x, y, θ), via the Cholesky factor of the
/// covariance; returns the mean when the information is not positive definite or scale = 0.
fn sample_gaussian(mean: &Pose2, info: &[[f64; 3]; 3], scale: f64, rng: &mut impl Rng) -> Pose2 {
    if scale <= 0.0 {
        return *mean;
    }
    let mut cov = [[0.0; 3]; 3];
    for k in 0..3 {
        let mut e = [0.0; 3];
        e[k] = 1.0;
        let Some(col) = solve3(info, &e) else {
            return *mean;
        };
        for r in 0..3 {
            cov[r][k] = col[r];
        }
    }
    // Cholesky of the 3 × 3 covariance.
    let mut l = [[0.0f64; 3]; 3];
    for i in 0..3 {
        for j in 0..=i {
            let s = cov[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s <= 0.0 || !s.is_finite() {
                    return *mean;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let z: [f64; 3] = std::array::from_fn(|_| {
        let v: f64 = StandardNormal.sample(rng);
        v.clamp(-3.0, 3.0) * scale
    });
    let d: [f64; 3] = std::array::from_fn(|i| (0..=i).map(|k| l[i][k] * z[k]).sum());
    Pose2::new(mean.x_m + d[0], mean.y_m + d[1], mean.theta_rad + d[2])
}

/// Normalised weights from log-weights (max-shifted for stability).
#[must_use]
pub fn normalized_weights(log_weights: &[f64]) -> Vec<f64> {
    let max = log_weights
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return vec![1.0 / log_weights.len().max(1) as f64; log_weights.len()];
    }
    let w: Vec<f64> = log_weights.iter().map(|l| (l - max).exp()).collect();
    let sum: f64 = w.iter().sum();
    w.into_iter().map(|v| v / sum).collect()
}

/// Effective sample size 1 / Σ wᵢ² of normalised weights.
#[must_use]
pub fn effective_sample_size(weights: &[f64]) -> f64 {
    let s: f64 = weights.iter().map(|w| w * w).sum();
    if s > 0.0 { 1.0 / s } else { 0.0 }
}

/// Systematic resampling: indices of the survivors, `weights.len()` of them, in order.
pub fn systematic_resample(weights: &[f64], rng: &mut impl Rng) -> Vec<usize> {
    let n = weights.len();
    if n == 0 {
        return Vec::new();
    }
    let step = 1.0 / n as f64;
    let mut u = rng.random::<f64>() * step;
    let mut out = Vec::with_capacity(n);
    let mut cum = weights[0];
    let mut i = 0;
    for _ in 0..n {
        while u > cum && i + 1 < n {
            i += 1;
            cum += weights[i];
        }
        out.push(i);
        u += step;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn weights_and_neff() {
        let w = normalized_weights(&[0.0, 0.0, 0.0, 0.0]);
        assert!((effective_sample_size(&w) - 4.0).abs() < 1e-12);
        let w = normalized_weights(&[0.0, -1000.0, -1000.0]);
        assert!((effective_sample_size(&w) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn systematic_resampling_follows_weights() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let idx = systematic_resample(&[0.5, 0.0, 0.25, 0.25], &mut rng);
        assert_eq!(idx.len(), 4);
        assert_eq!(idx.iter().filter(|&&i| i == 0).count(), 2);
        assert!(!idx.contains(&1));
        assert!(idx.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn gaussian_sample_has_the_covariance() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let info = [[1e4, 0.0, 0.0], [0.0, 4e4, 0.0], [0.0, 0.0, 1e6]];
        let n = 20_000;
        let mut sxx = 0.0;
        let mut syy = 0.0;
        for _ in 0..n {
            let p = sample_gaussian(&Pose2::IDENTITY, &info, 1.0, &mut rng);
            sxx += p.x_m * p.x_m;
            syy += p.y_m * p.y_m;
        }
        let (sx, sy) = ((sxx / f64::from(n)).sqrt(), (syy / f64::from(n)).sqrt());
        assert!(
            (sx - 0.01).abs() < 0.0008 && (sy - 0.005).abs() < 0.0004,
            "{sx} {sy}"
        );
    }

    /// A particle whose map holds the L-shaped room of `matching::tests`, mapped from the
    /// origin, standing at `local_from_robot`.
    fn particle_in_room(local_from_robot: Pose2) -> Particle {
        let mut submap = Submap::new(SubmapIndex(0), Pose2::IDENTITY, 0.05, 4096);
        let model = InsertionModel::default();
        for p in [Pose2::IDENTITY, Pose2::new(-1.0, 1.0, 0.5)] {
            for _ in 0..3 {
                submap.insert_scan(&p, &crate::matching::tests::room_scan(&p), &model);
            }
        }
        let mut particle = Particle::new(local_from_robot);
        particle.submaps.push(submap);
        particle
    }

    /// One step with no odometry motion to a scan taken at `truth`.
    fn step_to(particle: &mut Particle, truth: &Pose2, matching: &MatchingOptions, seed: u64) {
        let scan = crate::matching::tests::room_scan(truth);
        let motion = MotionModelOptions::default();
        let insertion = InsertionModel::default();
        let filter = ParticleFilterOptions::default();
        let recovery = matching.recovery();
        let input = StepInput {
            node_index: 1,
            delta: Pose2::IDENTITY,
            scan: &scan,
            match_points: &scan.hits_robot_m,
            new_submap: None,
            resolution_m: 0.05,
            max_extent_cells: 4096,
            motion: &motion,
            matching,
            recovery: recovery.as_ref(),
            insertion: &insertion,
            filter: &filter,
        };
        particle.step(&input, &mut ChaCha8Rng::seed_from_u64(seed));
    }

    #[test]
    fn a_particle_that_lost_the_map_weighs_less_than_one_that_matched() {
        let truth = Pose2::new(0.3, -0.2, 0.1);
        let mut on_track = particle_in_room(Pose2::new(0.32, -0.18, 0.09));
        // 1.5 m and 0.6 rad off: beyond the recovery window too, so it falls back.
        let mut lost = particle_in_room(Pose2::new(1.8, -0.2, 0.7));
        let matching = MatchingOptions::default();
        step_to(&mut on_track, &truth, &matching, 1);
        step_to(&mut lost, &truth, &matching, 1);
        assert_eq!((on_track.matched, on_track.fallbacks), (1, 0));
        assert_eq!((lost.matched, lost.fallbacks), (0, 1));
        let w = normalized_weights(&[on_track.log_weight, lost.log_weight]);
        assert!(
            w[0] > 0.99,
            "matched {} vs lost {}: {w:?}",
            on_track.log_weight,
            lost.log_weight
        );
    }

    #[test]
    fn a_prediction_outside_the_window_is_recovered_by_the_wider_search() {
        let truth = Pose2::new(0.3, -0.2, 0.1);
        // 0.2 m and 0.2 rad off: outside the ±0.1 m / ±0.1 rad window, inside the recovery one.
        let start = Pose2::new(0.45, -0.33, -0.1);
        let narrow_only = MatchingOptions {
            recovery_linear_window_m: 0.0,
            recovery_angular_window_rad: 0.0,
            ..MatchingOptions::default()
        };
        let mut without = particle_in_room(start);
        step_to(&mut without, &truth, &narrow_only, 2);
        assert_eq!(without.recoveries, 0);
        let mut with = particle_in_room(start);
        step_to(&mut with, &truth, &MatchingOptions::default(), 2);
        assert_eq!((with.matched, with.recoveries), (1, 1));
        let e = truth.between(&with.local_from_robot);
        assert!(
            e.translation_norm_m() < 0.03 && e.theta_rad.abs() < 0.02,
            "recovered pose off by {e:?}"
        );
        let e_without = truth.between(&without.local_from_robot);
        assert!(
            e_without.translation_norm_m() > e.translation_norm_m(),
            "{e_without:?} vs {e:?}"
        );
    }

    #[test]
    fn long_paths_drop_without_overflow() {
        let mut p = Particle::new(Pose2::IDENTITY);
        for i in 0..200_000 {
            p.path = Some(Arc::new(PathNode {
                node_index: i,
                local_from_robot: Pose2::IDENTITY,
                parent: p.path.take(),
            }));
        }
        assert_eq!(p.path_pose(199_999), Some(Pose2::IDENTITY));
        drop(p);
    }
}
