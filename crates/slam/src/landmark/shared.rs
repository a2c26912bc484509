//! Landmark estimates shared between robots (issue 4: cooperative landmark SLAM).
//!
//! Every robot periodically publishes the landmarks of its most probable particle built
//! from its **own** observations only ([`super::FastSlam::landmarks`]). A receiver keeps the
//! newest snapshot per sender ([`RemoteLandmarks`]): a newer snapshot replaces the older
//! one, so a repeated or re-sent message never adds information twice. The snapshots of all
//! senders are combined per landmark ([`RemoteLandmarks::combined`]) into one *external*
//! estimate, which the filter uses next to each particle's own EKF
//! ([`super::FastSlam::set_external_landmarks`]): the pose proposal and the weights see the
//! fusion of the two, while the particle's own EKF keeps absorbing only its own
//! observations (so what the robot publishes stays its own). A landmark the receiver has
//! never seen acts as a prior: its first observation already corrects the pose.
//!
//! Own and external estimates are not exactly independent: a receiver's poses were
//! corrected with the senders' maps, so its own landmarks are correlated with theirs.
//! [`FusionRule::CovarianceIntersection`] is consistent for any correlation (and
//! conservative); [`FusionRule::Independent`] (the information sum) is optimal only when
//! the correlation is negligible. Estimates farther apart than the Mahalanobis gate are not
//! fused (a robot whose map drifted does not drag the others along).
//!
//! All estimates must be in one frame (MR.CLAM: every robot starts at its ground-truth
//! pose, so every robot's map frame is the ground-truth frame).

use std::collections::BTreeMap;

use nalgebra::Matrix2;
use serde::Deserialize;

use super::ekf::{LandmarkEstimate, symmetric};

/// How two Gaussian estimates of one landmark are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FusionRule {
    /// Information sum `P⁻¹ = Pa⁻¹ + Pb⁻¹`: exact for independent estimates.
    Independent,
    /// Covariance intersection `P⁻¹ = ω Pa⁻¹ + (1 - ω) Pb⁻¹` with the closed-form weight
    /// `ω = tr Pb / (tr Pa + tr Pb)` (Niehsen 2002): consistent whatever the correlation.
    /// The default: own and received estimates are correlated (see the module docs).
    #[default]
    CovarianceIntersection,
}

/// Whether a covariance is usable: finite, symmetric within rounding, positive definite.
#[must_use]
pub fn is_valid(estimate: &LandmarkEstimate) -> bool {
    let p = &estimate.covariance_m2;
    estimate.mean_m.iter().all(|v| v.is_finite())
        && p.iter().all(|v| v.is_finite())
        && p[(0, 0)] > 0.0
        && p[(1, 1)] > 0.0
        && p.determinant() > 0.0
        && (p[(0, 1)] - p[(1, 0)]).abs() <= 1e-9 * (p[(0, 0)] + p[(1, 1)])
}

/// Squared Mahalanobis distance between two estimates' means under `Pa + Pb`.
#[must_use]
pub fn mahalanobis_sq(a: &LandmarkEstimate, b: &LandmarkEstimate) -> Option<f64> {
    let d = a.mean_m - b.mean_m;
    let s = (a.covariance_m2 + b.covariance_m2).try_inverse()?;
    Some((d.transpose() * s * d).x)
}

/// Fuses `b` into `a` by `rule`. `None` when either covariance is singular or the
/// estimates are farther apart than `gate_sq` (squared Mahalanobis distance).
#[must_use]
pub fn fuse(
    a: &LandmarkEstimate,
    b: &LandmarkEstimate,
    rule: FusionRule,
    gate_sq: f64,
) -> Option<LandmarkEstimate> {
    if mahalanobis_sq(a, b)? > gate_sq {
        return None;
    }
    let ia = a.covariance_m2.try_inverse()?;
    let ib = b.covariance_m2.try_inverse()?;
    let (wa, wb) = match rule {
        FusionRule::Independent => (1.0, 1.0),
        FusionRule::CovarianceIntersection => {
            let (ta, tb) = (a.covariance_m2.trace(), b.covariance_m2.trace());
            let w = tb / (ta + tb);
            (w, 1.0 - w)
        }
    };
    let info: Matrix2<f64> = ia * wa + ib * wb;
    let covariance_m2 = symmetric(&info.try_inverse()?);
    let mean_m = covariance_m2 * (ia * a.mean_m * wa + ib * b.mean_m * wb);
    let fused = LandmarkEstimate {
        mean_m,
        covariance_m2,
        num_observations: a.num_observations.saturating_add(b.num_observations),
    };
    is_valid(&fused).then_some(fused)
}

#[derive(Debug, Clone)]
struct Snapshot {
    stamp_ns: u64,
    landmarks: BTreeMap<u32, LandmarkEstimate>,
}

/// What a receiver does with one snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    /// Replaced the sender's previous snapshot; `invalid` estimates were dropped.
    Accepted { landmarks: usize, invalid: usize },
    /// Not newer than the sender's snapshot already held: ignored.
    Stale,
}

/// The newest landmark snapshot of every other robot, as one receiver holds them.
#[derive(Debug, Clone, Default)]
pub struct RemoteLandmarks {
    by_sender: BTreeMap<u32, Snapshot>,
}

impl RemoteLandmarks {
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes `sender`'s snapshot taken at `stamp_ns`, replacing its previous one (a full
    /// snapshot, never accumulated: receiving the same one twice changes nothing).
    pub fn receive(
        &mut self,
        sender: u32,
        stamp_ns: u64,
        landmarks: impl IntoIterator<Item = (u32, LandmarkEstimate)>,
    ) -> Received {
        if self
            .by_sender
            .get(&sender)
            .is_some_and(|s| s.stamp_ns >= stamp_ns)
        {
            return Received::Stale;
        }
        let mut kept = BTreeMap::new();
        let mut invalid = 0;
        for (id, estimate) in landmarks {
            if is_valid(&estimate) {
                kept.insert(id, estimate);
            } else {
                invalid += 1;
            }
        }
        let count = kept.len();
        self.by_sender.insert(
            sender,
            Snapshot {
                stamp_ns,
                landmarks: kept,
            },
        );
        Received::Accepted {
            landmarks: count,
            invalid,
        }
    }

    /// Landmarks held over all senders' snapshots.
    #[must_use]
    pub fn held_landmarks(&self) -> usize {
        self.by_sender.values().map(|s| s.landmarks.len()).sum()
    }

    /// Number of senders held.
    #[must_use]
    pub fn senders(&self) -> usize {
        self.by_sender.len()
    }

    /// One estimate per landmark: the senders' estimates fused in sender order; one that
    /// fails the gate against what is fused so far is left out.
    #[must_use]
    pub fn combined(&self, rule: FusionRule, gate_sq: f64) -> BTreeMap<u32, LandmarkEstimate> {
        let mut out: BTreeMap<u32, LandmarkEstimate> = BTreeMap::new();
        for snapshot in self.by_sender.values() {
            for (id, estimate) in &snapshot.landmarks {
                match out.get_mut(id) {
                    None => {
                        out.insert(*id, estimate.clone());
                    }
                    Some(so_far) => {
                        if let Some(f) = fuse(so_far, estimate, rule, gate_sq) {
                            *so_far = f;
                        }
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn est(x: f64, y: f64, var_x: f64, var_y: f64) -> LandmarkEstimate {
        LandmarkEstimate {
            mean_m: Vector2::new(x, y),
            covariance_m2: Matrix2::new(var_x, 0.0, 0.0, var_y),
            num_observations: 4,
        }
    }

    #[test]
    fn independent_fusion_is_the_information_sum() {
        let a = est(0.0, 0.0, 1.0, 1.0);
        let b = est(1.0, 0.0, 1.0, 1.0);
        let f = fuse(&a, &b, FusionRule::Independent, 100.0).unwrap();
        assert!((f.mean_m - Vector2::new(0.5, 0.0)).norm() < 1e-12);
        assert!((f.covariance_m2 - Matrix2::identity() * 0.5).norm() < 1e-12);
        assert_eq!(f.num_observations, 8);
        // A confident estimate dominates in the direction it is confident about.
        let sharp_x = est(1.0, 1.0, 0.01, 100.0);
        let f = fuse(&a, &sharp_x, FusionRule::Independent, 100.0).unwrap();
        assert!(
            (f.mean_m.x - 1.0).abs() < 0.02 && f.mean_m.y.abs() < 0.02,
            "{f:?}"
        );
    }

    #[test]
    fn covariance_intersection_never_claims_more_than_it_knows() {
        let a = est(0.0, 0.0, 1.0, 1.0);
        // Fusing an estimate with itself (total correlation) must not shrink it.
        let f = fuse(&a, &a, FusionRule::CovarianceIntersection, 100.0).unwrap();
        assert!((f.covariance_m2 - a.covariance_m2).norm() < 1e-12);
        assert!((f.mean_m - a.mean_m).norm() < 1e-12);
        let b = est(1.0, 0.0, 0.25, 0.25);
        let f = fuse(&a, &b, FusionRule::CovarianceIntersection, 100.0).unwrap();
        // Between the two, closer to the better one, not more confident than the sum.
        assert!(f.mean_m.x > 0.5 && f.mean_m.x < 1.0, "{f:?}");
        let sum = fuse(&a, &b, FusionRule::Independent, 100.0).unwrap();
        assert!(f.covariance_m2.trace() >= sum.covariance_m2.trace());
        assert!(f.covariance_m2.trace() <= a.covariance_m2.trace());
    }

    #[test]
    fn inconsistent_or_degenerate_estimates_are_not_fused() {
        let a = est(0.0, 0.0, 0.01, 0.01);
        let far = est(3.0, 0.0, 0.01, 0.01);
        assert!(fuse(&a, &far, FusionRule::Independent, 13.8).is_none());
        let mut singular = est(0.0, 0.0, 0.0, 1.0);
        singular.covariance_m2[(0, 0)] = 0.0;
        assert!(!is_valid(&singular));
        assert!(fuse(&a, &singular, FusionRule::Independent, 13.8).is_none());
    }

    #[test]
    fn a_newer_snapshot_replaces_and_a_repeat_adds_nothing() {
        let mut remote = RemoteLandmarks::new();
        let snap = vec![(7, est(1.0, 1.0, 0.04, 0.04))];
        assert_eq!(
            remote.receive(2, 100, snap.clone()),
            Received::Accepted {
                landmarks: 1,
                invalid: 0
            }
        );
        let once = remote.combined(FusionRule::Independent, 13.8);
        assert_eq!(remote.receive(2, 100, snap.clone()), Received::Stale);
        assert_eq!(remote.receive(2, 50, snap), Received::Stale);
        assert_eq!(remote.combined(FusionRule::Independent, 13.8), once);
        // A later snapshot of the same sender replaces, not accumulates.
        let mut bad = est(0.0, 0.0, 1.0, 1.0);
        bad.mean_m.x = f64::NAN;
        let later = vec![(7, est(1.1, 1.0, 0.02, 0.02)), (8, bad)];
        assert_eq!(
            remote.receive(2, 200, later),
            Received::Accepted {
                landmarks: 1,
                invalid: 1
            }
        );
        let c = remote.combined(FusionRule::Independent, 13.8);
        assert_eq!(c.len(), 1);
        assert!((c[&7].covariance_m2[(0, 0)] - 0.02).abs() < 1e-12);
        // A second sender's estimate is fused with the first one's.
        remote.receive(3, 150, vec![(7, est(0.9, 1.0, 0.02, 0.02))]);
        let c = remote.combined(FusionRule::Independent, 13.8);
        assert!((c[&7].mean_m.x - 1.0).abs() < 1e-9);
        assert!((c[&7].covariance_m2[(0, 0)] - 0.01).abs() < 1e-12);
        assert_eq!(remote.senders(), 2);
    }
}
