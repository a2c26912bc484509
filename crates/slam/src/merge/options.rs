//! Parameters of the multi-robot merge (`MergeOptions`): inter-robot matching, pairwise
//! consistency, the global pose graph.

use crate::pose_graph::{RobustKernel, SolverOptions};
use serde::{Deserialize, Serialize};

/// Everything the merge can be configured with. Missing keys take the defaults; unknown keys
/// are errors.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MergeOptions {
    pub matching: InterMatchOptions,
    pub consistency: ConsistencyOptions,
    pub graph: GlobalGraphOptions,
}

/// The global search between sub-maps of different robots (no prior on the relative pose).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InterMatchOptions {
    /// Cells with a log-odds above this are the sub-map's occupied points (source cloud).
    pub occupied_log_odds: f32,
    /// Cell side of the coarse pyramid level searched over 360° and the whole overlap.
    pub coarse_resolution_m: f64,
    /// Branch-and-bound depth of the coarse level (block side 2^depth coarse cells). Speed
    /// only: branch and bound returns the exhaustive optimum at any depth. 5 (was 4): on
    /// 3 intel segments (3000 scans, 362 pairs) the same matches and digest for depths 2-8,
    /// the process's CPU 175 / 64 / 40 / 33 / 31 s at depths 2 / 3 / 4 / 5 / 6 (the
    /// segments' own SLAM included); 5 takes most of the gain with half the grid memory
    /// of 6 (docs/benchmarks.md, session 12).
    pub coarse_depth: u32,
    /// A coarse optimum below this mean probability ends the pair (no match).
    pub coarse_min_score: f64,
    /// Voxel thinning of the source points of the coarse and the fine search.
    pub coarse_voxel_m: f32,
    pub fine_voxel_m: f32,
    /// Branch-and-bound depth of the fine level (the sub-map's own resolution).
    pub fine_depth: u32,
    /// Floor of the fine branch-and-bound search (mean probability of all source points,
    /// unknown cells included).
    pub fine_min_score: f64,
    /// The strict acceptance threshold: mean probability of the source points that land on
    /// observed cells of the target (free space reads low).
    pub min_score: f64,
    /// The same the other way round (target points in the source at the inverse pose):
    /// both sub-maps must explain each other.
    pub min_reverse_score: f64,
    /// Share of the points (each direction) that must land on observed cells.
    pub min_overlap: f64,
    /// A sub-map with fewer occupied points than this is not matched (too little structure).
    pub min_points: usize,
    /// Probability read for unknown and free cells.
    pub unknown_probability: f32,
    /// Only sub-maps whose index is a multiple of this are matched (consecutive sub-maps
    /// share half their scans, so 2 loses little and quarters the pairs). 1 = all.
    pub submap_stride: u32,
    /// Standard deviations of an accepted match (its information matrix, and PCM's noise).
    pub translation_sigma_m: f64,
    pub rotation_sigma_rad: f64,
}

impl Default for InterMatchOptions {
    fn default() -> Self {
        Self {
            occupied_log_odds: 0.8,
            coarse_resolution_m: 0.2,
            coarse_depth: 5,
            coarse_min_score: 0.4,
            coarse_voxel_m: 0.2,
            fine_voxel_m: 0.1,
            fine_depth: 3,
            fine_min_score: 0.2,
            min_score: 0.6,
            min_reverse_score: 0.6,
            min_overlap: 0.3,
            min_points: 40,
            unknown_probability: 0.1,
            submap_stride: 1,
            translation_sigma_m: 0.1,
            rotation_sigma_rad: 0.02,
        }
    }
}

/// Pairwise consistency maximisation (Mangelson et al. 2018).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsistencyOptions {
    /// Two constraints are consistent when the squared Mahalanobis norm of their cycle error
    /// is below this (χ² with 3 degrees of freedom; 11.34 is the 99 % quantile).
    pub chi2_threshold: f64,
    /// Drift of a robot's own chain per sub-map step (standard deviations), the noise of the
    /// intra-robot part of a cycle.
    pub drift_translation_m_per_submap: f64,
    pub drift_rotation_rad_per_submap: f64,
    /// A pair of robots is connected only by a consistent set at least this large (1 would
    /// trust a lone match nothing can check).
    pub min_clique_size: usize,
    /// Exact maximum clique up to this many candidates per robot pair; greedy beyond.
    pub exact_clique_max_candidates: usize,
    /// Node budget of the exact search (then the best clique found so far is kept).
    pub exact_clique_node_budget: u64,
}

impl Default for ConsistencyOptions {
    fn default() -> Self {
        Self {
            chi2_threshold: 11.34,
            drift_translation_m_per_submap: 0.05,
            drift_rotation_rad_per_submap: 0.01,
            min_clique_size: 2,
            exact_clique_max_candidates: 48,
            exact_clique_node_budget: 200_000,
        }
    }
}

/// The one pose graph over all robots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GlobalGraphOptions {
    /// Robust kernel of inter-robot constraints (intra-robot ones are trusted).
    pub inter_kernel: RobustKernel,
    pub solver: SolverOptions,
}

impl Default for GlobalGraphOptions {
    fn default() -> Self {
        Self {
            inter_kernel: RobustKernel::Huber { delta: 2.0 },
            solver: SolverOptions {
                max_iterations: 30,
                initial_lambda: 1e-4,
                relative_cost_tolerance: 1e-9,
                outlier_squared_error: 100.0,
                max_rejection_rounds: 2,
            },
        }
    }
}

/// Options that would make the merge misbehave.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("invalid merge options: {0}")]
pub struct MergeOptionsError(pub String);

impl MergeOptions {
    /// Checks values the algorithms rely on.
    pub fn validate(&self) -> Result<(), MergeOptionsError> {
        let m = &self.matching;
        let bad = |what: &str| Err(MergeOptionsError(what.to_owned()));
        if !(m.coarse_resolution_m > 0.0 && m.coarse_resolution_m.is_finite()) {
            return bad("matching.coarse_resolution_m must be > 0");
        }
        if m.coarse_depth > 10 || m.fine_depth > 10 {
            return bad("matching.coarse_depth and fine_depth must be <= 10");
        }
        for (name, s) in [
            ("matching.coarse_min_score", m.coarse_min_score),
            ("matching.min_score", m.min_score),
            ("matching.min_reverse_score", m.min_reverse_score),
            ("matching.fine_min_score", m.fine_min_score),
            ("matching.min_overlap", m.min_overlap),
        ] {
            if !(0.0..=1.0).contains(&s) {
                return Err(MergeOptionsError(format!("{name} must be in [0, 1]")));
            }
        }
        if !(m.coarse_voxel_m > 0.0 && m.fine_voxel_m > 0.0) {
            return bad("matching.coarse_voxel_m and fine_voxel_m must be > 0");
        }
        if m.submap_stride == 0 {
            return bad("matching.submap_stride must be >= 1");
        }
        if !(m.translation_sigma_m > 0.0 && m.rotation_sigma_rad > 0.0) {
            return bad("matching.translation_sigma_m and rotation_sigma_rad must be > 0");
        }
        let c = &self.consistency;
        if c.chi2_threshold.is_nan() || c.chi2_threshold <= 0.0 {
            return bad("consistency.chi2_threshold must be > 0");
        }
        if !(c.drift_translation_m_per_submap >= 0.0 && c.drift_rotation_rad_per_submap >= 0.0) {
            return bad("consistency drifts must be >= 0");
        }
        if c.min_clique_size == 0 {
            return bad("consistency.min_clique_size must be >= 1");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        assert_eq!(MergeOptions::default().validate(), Ok(()));
        let mut o = MergeOptions::default();
        o.matching.submap_stride = 0;
        let e = o.validate().unwrap_err().to_string();
        assert!(e.contains("submap_stride"), "{e}");
    }
}
