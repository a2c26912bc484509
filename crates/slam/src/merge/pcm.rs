//! Pairwise consistency maximisation (PCM; Mangelson, Dominic, Eustice, Vasudevan, ICRA
//! 2018) for the inter-robot matches of one pair of robots.
//!
//! Matches `k` (sub-maps `a_k` of robot r, `b_k` of robot s) and `l` are consistent when the
//! cycle `a_k -> b_k` (match k), `b_k -> b_l` (robot s's own chain), `b_l -> a_l` (match l
//! reversed), `a_l -> a_k` (robot r's chain) closes: the squared Mahalanobis norm of
//! `T_k⁻¹ · (a_k_from_a_l) · T_l · (b_l_from_b_k)` is below the χ² threshold. The cycle's
//! covariance (diagonal, isotropic in translation) adds both matches' noise, a drift per
//! sub-map step of each chain, and the rotation uncertainty times the lever arm between the
//! two matches. The largest set of pairwise consistent matches (maximum clique) is kept.

use super::clique::{ConsistencyGraph, maximum_clique};
use super::options::{ConsistencyOptions, InterMatchOptions};
use super::types::InterConstraintId;
use crate::pose::Pose2;

/// A match as PCM sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcmCandidate {
    pub id: InterConstraintId,
    pub a_from_b: Pose2,
    pub score: f64,
    /// `robot_from_submap` of `id.a` (robot r's frame) and of `id.b` (robot s's frame).
    pub robot_from_a: Pose2,
    pub robot_from_b: Pose2,
}

/// Squared Mahalanobis norm of the cycle through matches `k` and `l`.
#[must_use]
pub fn cycle_squared_error(
    k: &PcmCandidate,
    l: &PcmCandidate,
    matching: &InterMatchOptions,
    options: &ConsistencyOptions,
) -> f64 {
    let ak_from_al = k.robot_from_a.between(&l.robot_from_a);
    let bl_from_bk = l.robot_from_b.between(&k.robot_from_b);
    let error = k.a_from_b.inverse() * ak_from_al * l.a_from_b * bl_from_bk;
    let gap = f64::from(k.id.a.index.0.abs_diff(l.id.a.index.0))
        + f64::from(k.id.b.index.0.abs_diff(l.id.b.index.0));
    let lever_m = ak_from_al
        .translation_norm_m()
        .max(bl_from_bk.translation_norm_m());
    cycle_chi2(
        (error.x_m, error.y_m, error.theta_rad),
        2.0,
        gap,
        lever_m,
        matching,
        options,
    )
}

/// Squared Mahalanobis norm of a cycle's error `(dx, dy, dθ)` under the merge's noise
/// model: `matches` inter-robot matches, `gap` sub-map steps along the robots' own chains
/// (drift per step) and the rotation noise times the lever arm `lever_m`.
#[must_use]
pub fn cycle_chi2(
    (dx, dy, dtheta): (f64, f64, f64),
    matches: f64,
    gap: f64,
    lever_m: f64,
    matching: &InterMatchOptions,
    options: &ConsistencyOptions,
) -> f64 {
    let rot_var = matches * matching.rotation_sigma_rad.powi(2)
        + options.drift_rotation_rad_per_submap.powi(2) * gap;
    let trans_var = matches * matching.translation_sigma_m.powi(2)
        + options.drift_translation_m_per_submap.powi(2) * gap
        + rot_var * lever_m * lever_m;
    (dx * dx + dy * dy) / trans_var + dtheta * dtheta / rot_var
}

/// Indices (into `candidates`) of the maximum pairwise-consistent set; empty when it is
/// smaller than `min_clique_size`. `candidates` must be in a canonical order (by id) for the
/// answer to be a function of the set.
#[must_use]
pub fn maximum_consistent_set(
    candidates: &[PcmCandidate],
    matching: &InterMatchOptions,
    options: &ConsistencyOptions,
) -> Vec<usize> {
    let mut graph = ConsistencyGraph::new(candidates.iter().map(|c| c.score).collect());
    for (i, k) in candidates.iter().enumerate() {
        for (j, l) in candidates.iter().enumerate().skip(i + 1) {
            if cycle_squared_error(k, l, matching, options) <= options.chi2_threshold {
                graph.connect(i, j);
            }
        }
    }
    let clique = maximum_clique(
        &graph,
        options.exact_clique_max_candidates,
        options.exact_clique_node_budget,
    );
    if clique.len() < options.min_clique_size {
        Vec::new()
    } else {
        clique
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::merge::types::SubmapKey;

    /// Robot r's sub-maps along x every 2 m; robot s's the same path in a frame rotated by
    /// 1 rad and shifted; matches between equal indices.
    fn candidate(index: u32, a_from_b: Option<Pose2>) -> PcmCandidate {
        let s_in_r = Pose2::new(3.0, -2.0, 1.0);
        let robot_from_a = Pose2::new(2.0 * f64::from(index), 0.0, 0.0);
        let robot_from_b = s_in_r.inverse() * robot_from_a;
        let truth = robot_from_a.between(&(s_in_r * robot_from_b));
        PcmCandidate {
            id: InterConstraintId {
                a: SubmapKey::new(0, index),
                b: SubmapKey::new(1, index),
            },
            a_from_b: a_from_b.unwrap_or(truth),
            score: 0.7,
            robot_from_a,
            robot_from_b,
        }
    }

    #[test]
    fn true_matches_agree_and_a_false_one_is_left_out() {
        let mut c: Vec<PcmCandidate> = (0..5).map(|i| candidate(i, None)).collect();
        c.push(candidate(5, Some(Pose2::new(0.5, 4.0, 2.0))));
        let m = InterMatchOptions::default();
        let o = ConsistencyOptions::default();
        assert!(cycle_squared_error(&c[0], &c[4], &m, &o) < 1e-9);
        assert!(cycle_squared_error(&c[0], &c[5], &m, &o) > o.chi2_threshold);
        assert_eq!(maximum_consistent_set(&c, &m, &o), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn a_lone_match_is_not_trusted() {
        let c = vec![candidate(0, None)];
        let m = InterMatchOptions::default();
        let o = ConsistencyOptions::default();
        assert!(maximum_consistent_set(&c, &m, &o).is_empty());
    }
}
