//! The one parameter set of the SLAM engine, cartographer-style: [`SlamOptions`] composes
//! the local SLAM options (`[local]`, [`LocalSlamOptions`]) and the global SLAM options
//! (`[global]`, [`GlobalSlamOptions`]). The shipped, commented file is
//! `crates/slam/config/default.toml`; `SlamOptions::default()` equals it (tested).
//! Every struct rejects unknown keys, and missing keys take the defaults.

use crate::local_slam::LocalSlamOptions;
use crate::matching::RefineOptions;
use crate::matching::branch_and_bound::SearchWindow;
use crate::pose_graph::{RobustKernel, SolverOptions};
use serde::{Deserialize, Serialize};

/// The shipped default parameter file (the same values as `SlamOptions::default()`).
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");

/// Everything the engine can be configured with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SlamOptions {
    pub local: LocalSlamOptions,
    pub global: GlobalSlamOptions,
}

/// A parameter file that could not be read.
#[derive(Debug, thiserror::Error)]
#[error("invalid SLAM options: {0}")]
pub struct OptionsError(String);

impl SlamOptions {
    /// Parses a TOML document (unknown keys are errors naming the key and line).
    pub fn from_toml_str(text: &str) -> Result<Self, OptionsError> {
        let options: Self = toml::from_str(text).map_err(|e| OptionsError(e.to_string()))?;
        options.validate()?;
        Ok(options)
    }

    /// Checks values that would make the engine misbehave.
    pub fn validate(&self) -> Result<(), OptionsError> {
        let g = &self.global;
        let lc = &g.loop_closure;
        let bad = |what: &str| Err(OptionsError(what.to_string()));
        if !(self.local.resolution_m > 0.0 && self.local.resolution_m.is_finite()) {
            return bad("local.resolution_m must be > 0");
        }
        if g.optimize_every_n_nodes == 0 {
            return bad("global.optimize_every_n_nodes must be >= 1");
        }
        if !(0.0..=1.0).contains(&lc.sampling_ratio) {
            return bad("global.loop_closure.sampling_ratio must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&lc.min_score) {
            return bad("global.loop_closure.min_score must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&lc.wide_min_score) {
            return bad("global.loop_closure.wide_min_score must be in [0, 1]");
        }
        for (name, w) in [
            ("global.loop_closure.search_window", &lc.search_window),
            (
                "global.loop_closure.search_window_growth_per_m",
                &lc.search_window_growth_per_m,
            ),
            (
                "global.loop_closure.max_search_window",
                &lc.max_search_window,
            ),
        ] {
            let ok = |v: f64| v >= 0.0 && v.is_finite();
            if !ok(w.linear_m) || !ok(w.angular_rad) {
                return Err(OptionsError(format!(
                    "{name}: linear_m and angular_rad must be finite and >= 0"
                )));
            }
        }
        if lc.branch_and_bound_depth > 10 {
            return bad("global.loop_closure.branch_and_bound_depth must be <= 10");
        }
        for (name, w) in [
            (
                "global.intra_submap_translation_weight",
                g.intra_submap_translation_weight,
            ),
            (
                "global.intra_submap_rotation_weight",
                g.intra_submap_rotation_weight,
            ),
            (
                "global.consecutive_translation_weight",
                g.consecutive_translation_weight,
            ),
            (
                "global.consecutive_rotation_weight",
                g.consecutive_rotation_weight,
            ),
            (
                "global.loop_closure.translation_weight",
                lc.translation_weight,
            ),
            ("global.loop_closure.rotation_weight", lc.rotation_weight),
        ] {
            if !(w >= 0.0 && w.is_finite()) {
                return Err(OptionsError(format!("{name} must be a finite weight >= 0")));
            }
        }
        Ok(())
    }
}

/// Global SLAM: the pose graph and loop closure (the `[global]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GlobalSlamOptions {
    /// Optimise the graph after this many new inserted nodes (if loop closures were added).
    pub optimize_every_n_nodes: u32,
    /// Weights (1/σ², in 1/m² and 1/rad²) of node-in-sub-map constraints from local SLAM.
    pub intra_submap_translation_weight: f64,
    pub intra_submap_rotation_weight: f64,
    /// Weights of the relative pose between consecutive inserted nodes (local SLAM).
    pub consecutive_translation_weight: f64,
    pub consecutive_rotation_weight: f64,
    /// Solver settings for the periodic optimisations.
    pub solver: SolverOptions,
    /// Solver settings for the final optimisation in `finish()`.
    pub final_solver: SolverOptions,
    pub loop_closure: LoopClosureOptions,
}

impl Default for GlobalSlamOptions {
    fn default() -> Self {
        Self {
            optimize_every_n_nodes: 90,
            intra_submap_translation_weight: 1e4,
            intra_submap_rotation_weight: 1e5,
            consecutive_translation_weight: 1e4,
            consecutive_rotation_weight: 1e5,
            solver: SolverOptions {
                max_iterations: 10,
                initial_lambda: 1e-4,
                relative_cost_tolerance: 1e-5,
                // Off: see config/default.toml (the check keeps the incumbent map).
                outlier_squared_error: 0.0,
                max_rejection_rounds: 2,
            },
            final_solver: SolverOptions {
                max_iterations: 50,
                initial_lambda: 1e-4,
                relative_cost_tolerance: 1e-8,
                outlier_squared_error: 0.0,
                max_rejection_rounds: 3,
            },
            loop_closure: LoopClosureOptions::default(),
        }
    }
}

/// Which node/sub-map pairs are matched and how matches become constraints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopClosureOptions {
    /// Fraction of inserted nodes that search for loop closures (deterministic sampler).
    pub sampling_ratio: f64,
    /// A searching node is matched against at most this many sub-maps, the nearest first.
    pub max_submaps_per_node: u32,
    /// Sub-maps whose index is within this of one of the node's own sub-maps are skipped
    /// (local SLAM already ties them to the node).
    pub min_submap_index_gap: u32,
    /// Candidates: finished sub-maps whose origin is this close to the node (current
    /// global estimate).
    pub max_constraint_distance_m: f64,
    /// Search window around the current estimate of the node in the sub-map, right after
    /// a loop closure was accepted.
    pub search_window: SearchWindow,
    /// Growth of the window (and of `max_constraint_distance_m`) per metre travelled since
    /// the pair's graph distance (see `pose_graph::distance`): local SLAM drifts with distance.
    pub search_window_growth_per_m: SearchWindow,
    /// The window never grows beyond this.
    pub max_search_window: SearchWindow,
    /// Levels of the precomputed max grids (block side 2^depth cells).
    pub branch_and_bound_depth: u32,
    /// Minimum mean probability of the scan points for a match to be accepted.
    pub min_score: f64,
    /// Minimum score when the window has grown beyond `search_window` (a wide search
    /// has more chances of a wrong match scoring high: stricter acceptance).
    pub wide_min_score: f64,
    /// Probability of never-observed cells while matching.
    pub unknown_probability: f32,
    /// Voxel size thinning the scan before matching.
    pub voxel_size_m: f32,
    /// Most KiB of loop-closure matchers (a finished sub-map's precomputed max grids,
    /// ~0.5 MiB each in the simulated office) kept built; the least recently used beyond
    /// it are dropped and built again when a search needs them. Memory only: a matcher is
    /// a pure function of its sub-map, so results do not depend on it (the sub-maps one
    /// search round needs are always kept, whatever the bound).
    pub matcher_cache_kib: u64,
    /// Refinement of an accepted match on the interpolated sub-map.
    pub refine: RefineOptions,
    /// Constraint weights (1/σ²) and the robust kernel of loop-closure constraints.
    pub translation_weight: f64,
    pub rotation_weight: f64,
    pub kernel: RobustKernel,
}

impl Default for LoopClosureOptions {
    fn default() -> Self {
        Self {
            // 0.3 and 3 until session 11: more closures made the revisits tighter
            // (docs/benchmarks.md, "Session 11 accuracy work").
            sampling_ratio: 0.6,
            max_submaps_per_node: 5,
            min_submap_index_gap: 2,
            max_constraint_distance_m: 15.0,
            search_window: SearchWindow {
                linear_m: 4.0,
                angular_rad: 0.35,
            },
            // Off by default: on the whole intel log 0.05 m/m and 0.005 rad/m (with
            // wide_min_score 0.62) measured 0.3239 m against 0.3233 m without growth.
            search_window_growth_per_m: SearchWindow {
                linear_m: 0.0,
                angular_rad: 0.0,
            },
            max_search_window: SearchWindow {
                linear_m: 10.0,
                angular_rad: 0.8,
            },
            branch_and_bound_depth: 6,
            min_score: 0.55,
            wide_min_score: 0.62,
            unknown_probability: 0.1,
            voxel_size_m: 0.1,
            matcher_cache_kib: 4096,
            refine: RefineOptions {
                translation_weight: 0.1,
                rotation_weight: 0.1,
                ..RefineOptions::default()
            },
            translation_weight: 1e4,
            rotation_weight: 1e5,
            kernel: RobustKernel::Huber { delta: 3.0 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_equals_default() {
        let parsed = SlamOptions::from_toml_str(DEFAULT_TOML).expect("the shipped file parses");
        assert_eq!(parsed, SlamOptions::default());
    }

    #[test]
    fn unknown_keys_are_errors_naming_the_key() {
        let err = SlamOptions::from_toml_str("[global]\noptimise_every = 3\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("optimise_every"), "{err}");
        let err = SlamOptions::from_toml_str("[global.loop_closure]\nsampling_ratio = 3.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("sampling_ratio"), "{err}");
    }

    #[test]
    fn empty_file_is_the_default() {
        assert_eq!(
            SlamOptions::from_toml_str("").unwrap(),
            SlamOptions::default()
        );
    }
}
