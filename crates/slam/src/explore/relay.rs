//! Relay deployment (origin paper, Eq. 1: the area A is covered by N relay positions).
//!
//! - [`plan_relays`]: given the explored map, a base (the console's position) and a link
//!   model, proposes up to N relay positions so that as much of the explored free area as
//!   possible has a usable link to the network rooted at the base. Greedy maximum coverage
//!   (the classic (1 − 1/e) approximation): each step adds the candidate, among those with a
//!   usable link to a node already connected to the base, that covers the most explored
//!   area not covered yet.
//! - [`BreadcrumbPolicy`]: a robot carrying relays drops one when its predicted link to the
//!   mesh falls below a threshold, with hysteresis and a minimum spacing between relays.
//!
//! The radio model itself lives in the simulator; here it is any [`LinkModel`].

use super::costmap::Costmap;
use super::navgrid::CellClass;
use super::search::distance_field;
use super::{ExploreError, positive};
use crate::grid::CellIndex;
use serde::{Deserialize, Serialize};

/// Predicted received signal strength between two positions (metres, map frame).
pub trait LinkModel {
    fn predicted_rssi_dbm(&self, a_m: (f64, f64), b_m: (f64, f64)) -> f64;
}

impl<F: Fn((f64, f64), (f64, f64)) -> f64> LinkModel for F {
    fn predicted_rssi_dbm(&self, a_m: (f64, f64), b_m: (f64, f64)) -> f64 {
        self(a_m, b_m)
    }
}

/// Relay planner parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RelayPlanOptions {
    /// A link is usable at or above this predicted RSSI.
    pub min_rssi_dbm: f64,
    /// Lattice of candidate relay positions (traversable cells a robot can reach).
    pub candidate_spacing_m: f64,
    /// Lattice on which the explored free area is sampled for coverage.
    pub sample_spacing_m: f64,
    /// Both spacings are doubled until candidates × samples is at most this (bounds the
    /// number of link-model calls).
    pub max_link_evaluations: usize,
}

impl Default for RelayPlanOptions {
    fn default() -> Self {
        Self {
            min_rssi_dbm: -75.0,
            candidate_spacing_m: 1.0,
            sample_spacing_m: 1.0,
            max_link_evaluations: 4_000_000,
        }
    }
}

/// The proposed relays and what they achieve.
#[derive(Debug, Clone, PartialEq)]
pub struct RelayPlan {
    /// New relay positions in the order they were chosen (metres, map frame).
    pub relays_m: Vec<(f64, f64)>,
    /// For each new relay, the node it links to: 0 the base, 1..=E the existing relays,
    /// E+1.. the new relays in order.
    pub uplink: Vec<usize>,
    /// Fraction of the sampled explored free area with a usable link to the network,
    /// before and after the new relays.
    pub covered_before: f64,
    pub covered_after: f64,
    /// Number of coverage samples, and the spacings actually used.
    pub samples: usize,
    pub candidate_spacing_m: f64,
    pub sample_spacing_m: f64,
}

/// Greedy relay placement (see the module docs). `existing_m` are relays already in
/// place (connected or not: they join the network only when linked to it).
pub fn plan_relays(
    costmap: &Costmap,
    base_m: (f64, f64),
    existing_m: &[(f64, f64)],
    max_new_relays: usize,
    link: &impl LinkModel,
    options: &RelayPlanOptions,
) -> Result<RelayPlan, ExploreError> {
    positive("candidate_spacing_m", options.candidate_spacing_m)?;
    positive("sample_spacing_m", options.sample_spacing_m)?;
    if !options.min_rssi_dbm.is_finite() {
        return Err(ExploreError::InvalidParameter {
            name: "min_rssi_dbm",
            reason: format!("must be finite, got {}", options.min_rssi_dbm),
        });
    }
    let nav = costmap.nav();
    let res = nav.resolution_m();
    // Cells a robot can reach from the base (when the base is on the map); otherwise every
    // traversable cell.
    let base_cell = nav.cell_of(base_m.0, base_m.1);
    let reach = costmap
        .nearest_traversable(base_cell, 1.0)
        .and_then(|c| distance_field(costmap, c, usize::MAX).ok());
    let reachable = |c: CellIndex| match &reach {
        Some(f) => f.cost(c).is_some(),
        None => costmap.traversable(c),
    };
    let (mut cand_step, mut sample_step) = (
        (options.candidate_spacing_m / res).round().max(1.0) as usize,
        (options.sample_spacing_m / res).round().max(1.0) as usize,
    );
    let lattice = |step: usize, keep: &dyn Fn(usize) -> bool| -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        for y in (step / 2..nav.height()).step_by(step) {
            for x in (step / 2..nav.width()).step_by(step) {
                let i = y * nav.width() + x;
                if keep(i) {
                    out.push(nav.cell_center_m(nav.cell_at(i)));
                }
            }
        }
        out
    };
    let is_candidate = |i: usize| reachable(nav.cell_at(i));
    let is_sample = |i: usize| nav.cells()[i] == CellClass::Free;
    let (candidates, samples) = loop {
        let c = lattice(cand_step, &is_candidate);
        let s = lattice(sample_step, &is_sample);
        if c.len().saturating_mul(s.len()) <= options.max_link_evaluations
            || (cand_step > nav.width().max(nav.height())
                && sample_step > nav.width().max(nav.height()))
        {
            break (c, s);
        }
        cand_step *= 2;
        sample_step *= 2;
    };
    let usable =
        |a: (f64, f64), b: (f64, f64)| link.predicted_rssi_dbm(a, b) >= options.min_rssi_dbm;

    // The network: base, then existing relays as they become connected.
    let mut nodes: Vec<(f64, f64)> = vec![base_m];
    let mut node_ids: Vec<usize> = vec![0];
    let mut pending: Vec<(usize, (f64, f64))> = existing_m
        .iter()
        .copied()
        .enumerate()
        .map(|(k, p)| (k + 1, p))
        .collect();
    loop {
        let before = pending.len();
        pending.retain(|&(id, p)| {
            if nodes.iter().any(|&n| usable(n, p)) {
                nodes.push(p);
                node_ids.push(id);
                false
            } else {
                true
            }
        });
        if pending.len() == before {
            break;
        }
    }
    let mut covered: Vec<bool> = samples
        .iter()
        .map(|&s| nodes.iter().any(|&n| usable(n, s)))
        .collect();
    let count = |v: &[bool]| v.iter().filter(|&&b| b).count();
    let frac = |n: usize| {
        if samples.is_empty() {
            1.0
        } else {
            n as f64 / samples.len() as f64
        }
    };
    let covered_before = frac(count(&covered));

    // Which samples each candidate covers, and which candidates are linked to the network
    // (and through which node).
    let cover: Vec<Vec<usize>> = candidates
        .iter()
        .map(|&c| {
            (0..samples.len())
                .filter(|&s| usable(c, samples[s]))
                .collect()
        })
        .collect();
    let mut uplink_of: Vec<Option<usize>> = candidates
        .iter()
        .map(|&c| {
            nodes
                .iter()
                .zip(&node_ids)
                .find(|&(&n, _)| usable(n, c))
                .map(|(_, &id)| id)
        })
        .collect();
    let mut chosen = vec![false; candidates.len()];
    let mut relays_m = Vec::new();
    let mut uplink = Vec::new();
    let first_new_id = existing_m.len() + 1;
    for _ in 0..max_new_relays {
        let mut best: Option<(usize, usize)> = None;
        for (k, cov) in cover.iter().enumerate() {
            if chosen[k] || uplink_of[k].is_none() {
                continue;
            }
            let gain = cov.iter().filter(|&&s| !covered[s]).count();
            if gain > 0 && best.is_none_or(|(_, g)| gain > g) {
                best = Some((k, gain));
            }
        }
        let Some((k, _)) = best else {
            break;
        };
        chosen[k] = true;
        let p = candidates[k];
        let id = first_new_id + relays_m.len();
        relays_m.push(p);
        uplink.push(uplink_of[k].unwrap_or(0));
        for &s in &cover[k] {
            covered[s] = true;
        }
        for (j, &c) in candidates.iter().enumerate() {
            if uplink_of[j].is_none() && usable(p, c) {
                uplink_of[j] = Some(id);
            }
        }
    }
    Ok(RelayPlan {
        relays_m,
        uplink,
        covered_before,
        covered_after: frac(count(&covered)),
        samples: samples.len(),
        candidate_spacing_m: cand_step as f64 * res,
        sample_spacing_m: sample_step as f64 * res,
    })
}

/// Breadcrumb policy parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BreadcrumbOptions {
    /// Drop a relay when the predicted link to the mesh falls below this.
    pub drop_below_dbm: f64,
    /// After a drop (and at the start) the policy re-arms only once the link is back above
    /// `drop_below_dbm + hysteresis_db`.
    pub hysteresis_db: f64,
    /// No drop closer than this to another relay or mesh node.
    pub min_spacing_m: f64,
    /// Below this the robot is already cut off: dropping there connects nothing.
    pub lost_below_dbm: f64,
}

impl Default for BreadcrumbOptions {
    fn default() -> Self {
        Self {
            drop_below_dbm: -72.0,
            hysteresis_db: 4.0,
            min_spacing_m: 3.0,
            lost_below_dbm: -88.0,
        }
    }
}

/// What the agent should do with its relays now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BreadcrumbDecision {
    /// Drop a relay here (metres, map frame: the robot's position).
    Drop { at_m: (f64, f64) },
    /// Keep going; the reason says why nothing is dropped.
    Keep(KeepReason),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeepReason {
    NoRelaysLeft,
    LinkGood,
    /// Link weak, but the policy has not re-armed since the last drop.
    NotArmed,
    /// Link weak, but another relay or node is closer than the minimum spacing.
    TooClose,
    /// Link already below the lost threshold.
    Disconnected,
}

/// The breadcrumb policy of one robot (state: relays left, armed, its own drops).
#[derive(Debug, Clone)]
pub struct BreadcrumbPolicy {
    options: BreadcrumbOptions,
    relays_left: u32,
    armed: bool,
    dropped_m: Vec<(f64, f64)>,
}

impl BreadcrumbPolicy {
    pub fn new(options: &BreadcrumbOptions, relays: u32) -> Result<Self, ExploreError> {
        positive("min_spacing_m", options.min_spacing_m)?;
        super::non_negative("hysteresis_db", options.hysteresis_db)?;
        if !(options.drop_below_dbm.is_finite()
            && options.lost_below_dbm.is_finite()
            && options.lost_below_dbm < options.drop_below_dbm)
        {
            return Err(ExploreError::InvalidParameter {
                name: "lost_below_dbm",
                reason: format!(
                    "need finite lost_below_dbm < drop_below_dbm, got {} and {}",
                    options.lost_below_dbm, options.drop_below_dbm
                ),
            });
        }
        Ok(Self {
            options: options.clone(),
            relays_left: relays,
            armed: false,
            dropped_m: Vec::new(),
        })
    }

    #[must_use]
    pub fn relays_left(&self) -> u32 {
        self.relays_left
    }

    /// Relays this policy decided to drop, in order.
    #[must_use]
    pub fn dropped_m(&self) -> &[(f64, f64)] {
        &self.dropped_m
    }

    /// Decides from the robot's position, the positions it is about to drive through
    /// (`ahead_m`, e.g. the next metre or two of its path; may be empty) and the mesh
    /// nodes' positions (base, relays, other robots it relies on), with the link model.
    /// The link to the mesh is the best link to any node, this policy's own drops
    /// included; the *predicted* link is the worst of that over the robot's position and
    /// the positions ahead, so a relay is dropped before a corner cuts the link, not after.
    pub fn update(
        &mut self,
        robot_m: (f64, f64),
        ahead_m: &[(f64, f64)],
        mesh_nodes_m: &[(f64, f64)],
        link: &impl LinkModel,
    ) -> BreadcrumbDecision {
        let best_at = |p: (f64, f64)| {
            mesh_nodes_m
                .iter()
                .chain(&self.dropped_m)
                .map(|&n| link.predicted_rssi_dbm(n, p))
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let current = best_at(robot_m);
        let predicted = ahead_m.iter().map(|&p| best_at(p)).fold(current, f64::min);
        let nearest = mesh_nodes_m
            .iter()
            .map(|n| (n.0 - robot_m.0).hypot(n.1 - robot_m.1))
            .fold(f64::INFINITY, f64::min);
        self.update_with_rssi(robot_m, current, predicted, nearest)
    }

    /// Decides from link predictions made elsewhere: `current_rssi_dbm` at the robot,
    /// `predicted_rssi_dbm` the worst expected over where it is going (≤ current), and
    /// `nearest_node_m` the distance to the nearest relay or node (this policy's own drops
    /// are checked too).
    pub fn update_with_rssi(
        &mut self,
        robot_m: (f64, f64),
        current_rssi_dbm: f64,
        predicted_rssi_dbm: f64,
        nearest_node_m: f64,
    ) -> BreadcrumbDecision {
        let own = self
            .dropped_m
            .iter()
            .map(|n| (n.0 - robot_m.0).hypot(n.1 - robot_m.1))
            .fold(f64::INFINITY, f64::min);
        let nearest_m = nearest_node_m.min(own);
        let o = &self.options;
        if self.relays_left == 0 {
            return BreadcrumbDecision::Keep(KeepReason::NoRelaysLeft);
        }
        let predicted = predicted_rssi_dbm.min(current_rssi_dbm);
        if predicted >= o.drop_below_dbm + o.hysteresis_db {
            self.armed = true;
        }
        if predicted >= o.drop_below_dbm {
            return BreadcrumbDecision::Keep(KeepReason::LinkGood);
        }
        if current_rssi_dbm.is_nan() || current_rssi_dbm < o.lost_below_dbm {
            return BreadcrumbDecision::Keep(KeepReason::Disconnected);
        }
        if !self.armed {
            return BreadcrumbDecision::Keep(KeepReason::NotArmed);
        }
        if nearest_m < o.min_spacing_m {
            return BreadcrumbDecision::Keep(KeepReason::TooClose);
        }
        self.armed = false;
        self.relays_left -= 1;
        self.dropped_m.push(robot_m);
        BreadcrumbDecision::Drop { at_m: robot_m }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Free-space log-distance model: −40 dBm at 1 m, exponent 2.
    fn free_space(a: (f64, f64), b: (f64, f64)) -> f64 {
        let d = (a.0 - b.0).hypot(a.1 - b.1).max(0.1);
        -40.0 - 20.0 * d.log10()
    }

    #[test]
    fn breadcrumbs_drop_once_per_weak_zone_with_spacing() {
        let mut p = BreadcrumbPolicy::new(&BreadcrumbOptions::default(), 2).unwrap();
        let base = [(0.0, 0.0)];
        let mut drops = Vec::new();
        // Drive away from the base along x: −72 dBm is reached at 10^(32/20) ≈ 39.8 m.
        for k in 0..2000 {
            let x = f64::from(k) * 0.1;
            if let BreadcrumbDecision::Drop { at_m } = p.update((x, 0.0), &[], &base, &free_space) {
                drops.push(at_m);
            }
        }
        assert_eq!(drops.len(), 2, "{drops:?}");
        assert!((drops[0].0 - 39.9).abs() < 0.15, "{drops:?}");
        // The second drop is where the first relay's link fades (~39.8 m further).
        assert!((drops[1].0 - drops[0].0 - 39.9).abs() < 0.3, "{drops:?}");
        assert_eq!(p.relays_left(), 0);
        assert_eq!(
            p.update((500.0, 0.0), &[], &base, &free_space),
            BreadcrumbDecision::Keep(KeepReason::NoRelaysLeft)
        );
    }

    #[test]
    fn breadcrumbs_drop_before_the_link_is_cut_ahead() {
        let mut p = BreadcrumbPolicy::new(&BreadcrumbOptions::default(), 1).unwrap();
        // A wall at x = 10 takes 40 dB: the link is fine here, gone just ahead.
        let walled = |a: (f64, f64), b: (f64, f64)| {
            free_space(a, b)
                - if (a.0 - 10.0) * (b.0 - 10.0) < 0.0 {
                    40.0
                } else {
                    0.0
                }
        };
        let base = [(0.0, 0.0)];
        assert_eq!(
            p.update((5.0, 0.0), &[(6.0, 0.0)], &base, &walled),
            BreadcrumbDecision::Keep(KeepReason::LinkGood)
        );
        assert_eq!(
            p.update((9.5, 0.0), &[(10.5, 0.0)], &base, &walled),
            BreadcrumbDecision::Drop { at_m: (9.5, 0.0) }
        );
    }

    #[test]
    fn breadcrumb_hysteresis_spacing_and_disconnection() {
        let o = BreadcrumbOptions::default();
        let mut p = BreadcrumbPolicy::new(&o, 3).unwrap();
        // Not armed until the link has been good.
        assert_eq!(
            p.update_with_rssi((0.0, 0.0), -75.0, -75.0, 10.0),
            BreadcrumbDecision::Keep(KeepReason::NotArmed)
        );
        assert_eq!(
            p.update_with_rssi((0.0, 0.0), -60.0, -60.0, 10.0),
            BreadcrumbDecision::Keep(KeepReason::LinkGood)
        );
        assert_eq!(
            p.update_with_rssi((0.0, 0.0), -75.0, -75.0, 1.0),
            BreadcrumbDecision::Keep(KeepReason::TooClose)
        );
        assert_eq!(
            p.update_with_rssi((0.0, 0.0), -95.0, -95.0, 10.0),
            BreadcrumbDecision::Keep(KeepReason::Disconnected)
        );
        assert_eq!(
            p.update_with_rssi((5.0, 0.0), -75.0, -75.0, 10.0),
            BreadcrumbDecision::Drop { at_m: (5.0, 0.0) }
        );
        // Flapping just around the threshold does not drop again until re-armed.
        assert_eq!(
            p.update_with_rssi((9.0, 0.0), -71.0, -71.0, 10.0),
            BreadcrumbDecision::Keep(KeepReason::LinkGood)
        );
        assert_eq!(
            p.update_with_rssi((10.0, 0.0), -73.0, -73.0, 10.0),
            BreadcrumbDecision::Keep(KeepReason::NotArmed)
        );
        // Own drops count for the spacing even when the caller does not know them yet.
        p.update_with_rssi((6.0, 0.0), -50.0, -50.0, 10.0);
        assert_eq!(
            p.update_with_rssi((6.0, 0.0), -73.0, -73.0, 10.0),
            BreadcrumbDecision::Keep(KeepReason::TooClose)
        );
        assert_eq!(p.relays_left(), 2);
        let bad = BreadcrumbOptions {
            lost_below_dbm: -50.0,
            ..o
        };
        assert!(BreadcrumbPolicy::new(&bad, 1).is_err());
    }
}
