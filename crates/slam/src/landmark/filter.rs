//! The FastSLAM particle filter.

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use crate::pose::{Pose2, normalize_angle};

use super::ekf::{EkfUpdate, LandmarkEstimate};
use super::error::LandmarkError;
use super::measurement::{self, RangeBearing};
use super::motion::{MotionIncrement, VelocityInput, step_pose};
use super::options::{LandmarkSlamOptions, Proposal};
use super::path::{self, PathNode, PathPoint};
use super::resample;
use super::shared::{self, FusionRule};

/// One hypothesis: pose at the last sampling instant, its path, and its landmark map.
/// Landmarks are indexed by slot (see [`FastSlam`]); `Arc`s are shared between particles
/// after resampling and copied only when that particle updates that landmark. Cloning a
/// particle is O(number of landmarks) pointer copies; for maps of thousands of landmarks a
/// balanced tree (log-N FastSLAM) would be the next step.
#[derive(Debug, Clone)]
struct Particle {
    map_from_robot: Pose2,
    landmarks: Vec<Option<Arc<LandmarkEstimate>>>,
    path: Option<Arc<PathNode>>,
}

/// Counters over the filter's life.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FilterStats {
    pub velocity_inputs: u64,
    pub observation_batches: u64,
    pub observations_used: u64,
    /// Non-finite, or closer than `min_range_m`: skipped.
    pub observations_invalid: u64,
    /// (particle, observation) pairs beyond the Mahalanobis gate, over all particles.
    pub gated_particle_observations: u64,
    /// Sampling instants without observation (long stretches of motion).
    pub motion_only_samples: u64,
    pub resamples: u64,
}

/// What one observation batch did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateReport {
    pub observations_used: usize,
    pub observations_invalid: usize,
    /// Landmarks seen for the first time by this batch.
    pub new_landmarks: usize,
    /// Fraction of (particle, observation) pairs that failed the gate.
    pub gated_fraction: f64,
    pub effective_sample_size: f64,
    pub resampled: bool,
}

/// A landmark of the best particle's map.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkMapEntry {
    pub landmark_id: u32,
    pub estimate: LandmarkEstimate,
}

#[derive(Debug, Default, Clone, Copy)]
struct ParticleOutcome {
    log_weight: f64,
    gated: u64,
}

/// FastSLAM 1.0 / 2.0 with known data association (see the module docs).
#[derive(Debug)]
pub struct FastSlam {
    options: LandmarkSlamOptions,
    particles: Vec<Particle>,
    log_weights: Vec<f64>,
    /// One random stream per particle slot (not per particle), so the result does not
    /// depend on rayon's scheduling and copies made by resampling draw different noise.
    slot_rngs: Vec<ChaCha8Rng>,
    resample_rng: ChaCha8Rng,
    slot_of_id: BTreeMap<u32, usize>,
    id_of_slot: Vec<u32>,
    increment: MotionIncrement,
    last_stamp_ns: u64,
    velocity: (f64, f64),
    odom_from_robot: Pose2,
    online: Vec<PathPoint>,
    stats: FilterStats,
    /// Other robots' combined estimates by slot (see [`super::shared`]); empty alone.
    external: Vec<Option<LandmarkEstimate>>,
    fusion_rule: FusionRule,
    /// Slots this robot has observed itself.
    observed: Vec<bool>,
}

impl FastSlam {
    /// Starts all particles at `map_from_robot` at `stamp_ns` (the map frame is defined by
    /// this initial pose: pass the identity for a map anchored at the start).
    pub fn new(
        options: LandmarkSlamOptions,
        seed: u64,
        stamp_ns: u64,
        map_from_robot: Pose2,
    ) -> Result<Self, LandmarkError> {
        options.validate()?;
        let n = options.num_particles;
        let start = PathPoint {
            stamp_ns,
            map_from_robot,
            odom_from_robot: Pose2::IDENTITY,
        };
        let root = Arc::new(PathNode {
            point: start,
            parent: None,
        });
        let particle = Particle {
            map_from_robot,
            landmarks: Vec::new(),
            path: Some(root),
        };
        let slot_rngs = (0..n)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(i as u64 + 1);
                rng
            })
            .collect();
        let mut resample_rng = ChaCha8Rng::seed_from_u64(seed);
        resample_rng.set_stream(0);
        Ok(Self {
            particles: vec![particle; n],
            log_weights: vec![0.0; n],
            slot_rngs,
            resample_rng,
            slot_of_id: BTreeMap::new(),
            id_of_slot: Vec::new(),
            increment: MotionIncrement::default(),
            last_stamp_ns: stamp_ns,
            velocity: (0.0, 0.0),
            odom_from_robot: Pose2::IDENTITY,
            online: vec![start],
            stats: FilterStats::default(),
            external: Vec::new(),
            fusion_rule: FusionRule::default(),
            observed: Vec::new(),
            options,
        })
    }

    #[must_use]
    pub fn options(&self) -> &LandmarkSlamOptions {
        &self.options
    }

    #[must_use]
    pub fn stats(&self) -> &FilterStats {
        &self.stats
    }

    /// Dead reckoning of the velocity inputs alone (no noise, no observations).
    #[must_use]
    pub fn odom_from_robot(&self) -> Pose2 {
        self.odom_from_robot
    }

    /// A new velocity, valid from its stamp; the previous one is integrated up to it.
    pub fn add_velocity(&mut self, input: &VelocityInput) -> Result<(), LandmarkError> {
        if !(input.v_mps.is_finite() && input.omega_radps.is_finite()) {
            return Err(LandmarkError::NonFiniteVelocity {
                stamp_ns: input.stamp_ns,
                v_mps: input.v_mps,
                omega_radps: input.omega_radps,
            });
        }
        self.advance_to(input.stamp_ns)?;
        self.velocity = (input.v_mps, input.omega_radps);
        self.stats.velocity_inputs += 1;
        if self.increment.travelled_m > self.options.max_unsampled_translation_m
            || self.increment.turned_rad > self.options.max_unsampled_rotation_rad
        {
            self.stats.motion_only_samples += 1;
            self.sample_and_update(&[]);
        }
        Ok(())
    }

    /// Observations taken at `stamp_ns` (one camera frame, say). Invalid ones (non-finite,
    /// too close) are skipped and counted.
    pub fn add_observations(
        &mut self,
        stamp_ns: u64,
        observations: &[RangeBearing],
    ) -> Result<UpdateReport, LandmarkError> {
        self.advance_to(stamp_ns)?;
        let mut valid = Vec::with_capacity(observations.len());
        let mut new_landmarks = 0;
        for z in observations {
            if !(z.range_m.is_finite()
                && z.bearing_rad.is_finite()
                && z.range_m >= self.options.min_range_m)
            {
                continue;
            }
            let slot = self.slot(z.landmark_id);
            if self.observed.len() <= slot {
                self.observed.resize(slot + 1, false);
            }
            if !self.observed[slot] {
                self.observed[slot] = true;
                new_landmarks += 1;
            }
            valid.push((slot, *z));
        }
        let invalid = observations.len() - valid.len();
        self.stats.observations_invalid += invalid as u64;
        if valid.is_empty() {
            let weights = resample::normalized_weights(&self.log_weights);
            return Ok(UpdateReport {
                observations_used: 0,
                observations_invalid: invalid,
                new_landmarks: 0,
                gated_fraction: 0.0,
                effective_sample_size: resample::effective_sample_size(&weights),
                resampled: false,
            });
        }
        self.stats.observation_batches += 1;
        self.stats.observations_used += valid.len() as u64;
        let (gated, effective_sample_size, resampled) = self.sample_and_update(&valid);
        let pairs = (valid.len() * self.particles.len()) as f64;
        Ok(UpdateReport {
            observations_used: valid.len(),
            observations_invalid: invalid,
            new_landmarks,
            gated_fraction: gated as f64 / pairs,
            effective_sample_size,
            resampled,
        })
    }

    /// The slot of a landmark id, allocated on first use.
    fn slot(&mut self, landmark_id: u32) -> usize {
        if let Some(&slot) = self.slot_of_id.get(&landmark_id) {
            return slot;
        }
        let slot = self.id_of_slot.len();
        self.slot_of_id.insert(landmark_id, slot);
        self.id_of_slot.push(landmark_id);
        slot
    }

    /// Replaces the other robots' combined landmark estimates (see [`super::shared`]):
    /// from now on the pose proposal and the weights use each particle's own estimate
    /// fused with these by `rule` (or these alone for a landmark the particle has not
    /// seen), while the particles' own EKFs keep fusing only this robot's observations.
    /// An empty map returns the filter to single-robot behaviour. Returns how many
    /// estimates were invalid (non-finite, not positive definite) and left out.
    pub fn set_external_landmarks(
        &mut self,
        landmarks: &BTreeMap<u32, LandmarkEstimate>,
        rule: FusionRule,
    ) -> usize {
        self.fusion_rule = rule;
        self.external.iter_mut().for_each(|e| *e = None);
        let mut invalid = 0;
        for (&id, estimate) in landmarks {
            if !shared::is_valid(estimate) {
                invalid += 1;
                continue;
            }
            let slot = self.slot(id);
            if self.external.len() <= slot {
                self.external.resize(slot + 1, None);
            }
            self.external[slot] = Some(estimate.clone());
        }
        invalid
    }

    fn advance_to(&mut self, stamp_ns: u64) -> Result<(), LandmarkError> {
        if stamp_ns < self.last_stamp_ns {
            return Err(LandmarkError::NonMonotonicStamp {
                previous_ns: self.last_stamp_ns,
                stamp_ns,
            });
        }
        let dt_s = (stamp_ns - self.last_stamp_ns) as f64 * 1e-9;
        let (v, w) = self.velocity;
        if dt_s > 0.0 && (v != 0.0 || w != 0.0) {
            let steps = (dt_s / self.options.max_integration_step_s).ceil().max(1.0);
            let h = dt_s / steps;
            for _ in 0..steps as u64 {
                self.increment.push_step(v * h, w * h, &self.options.motion);
                self.odom_from_robot = self.odom_from_robot * step_pose(v * h, w * h);
            }
        }
        self.last_stamp_ns = stamp_ns;
        Ok(())
    }

    /// Samples every particle's pose, fuses `observations`, reweights, maybe resamples.
    /// Returns (gated pairs, N_eff before resampling, resampled).
    fn sample_and_update(&mut self, observations: &[(usize, RangeBearing)]) -> (u64, f64, bool) {
        let options = &self.options;
        let increment = &self.increment;
        let stamp_ns = self.last_stamp_ns;
        let odom_from_robot = self.odom_from_robot;
        let external = Shared {
            by_slot: &self.external,
            rule: self.fusion_rule,
        };
        let outcomes: Vec<ParticleOutcome> = self
            .particles
            .par_iter_mut()
            .zip(self.slot_rngs.par_iter_mut())
            .with_min_len(8)
            .map(|(particle, rng)| {
                update_particle(
                    particle,
                    rng,
                    options,
                    increment,
                    observations,
                    &external,
                    stamp_ns,
                    odom_from_robot,
                )
            })
            .collect();
        self.increment = MotionIncrement::default();
        let mut gated = 0;
        for (lw, outcome) in self.log_weights.iter_mut().zip(&outcomes) {
            *lw += outcome.log_weight;
            gated += outcome.gated;
        }
        self.stats.gated_particle_observations += gated;
        let weights = resample::normalized_weights(&self.log_weights);
        let n_eff = resample::effective_sample_size(&weights);
        self.online.push(PathPoint {
            stamp_ns,
            map_from_robot: weighted_mean(&self.particles, &weights),
            odom_from_robot,
        });
        let n = self.particles.len();
        let resampled = n_eff < self.options.resample_neff_fraction * n as f64;
        if resampled {
            let parents = resample::systematic(&weights, &mut self.resample_rng);
            self.particles = parents.iter().map(|&i| self.particles[i].clone()).collect();
            self.log_weights.iter_mut().for_each(|lw| *lw = 0.0);
            self.stats.resamples += 1;
        } else {
            // Keep log-weights bounded: shift so the best is 0.
            let max = self
                .log_weights
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            if max.is_finite() {
                self.log_weights.iter_mut().for_each(|lw| *lw -= max);
            }
        }
        (gated, n_eff, resampled)
    }

    fn best_index(&self) -> usize {
        let mut best = 0;
        for (i, lw) in self.log_weights.iter().enumerate() {
            if *lw > self.log_weights[best] {
                best = i;
            }
        }
        best
    }

    /// Weighted mean of the particles' current poses (including motion not yet sampled).
    #[must_use]
    pub fn mean_pose(&self) -> Pose2 {
        let weights = resample::normalized_weights(&self.log_weights);
        weighted_mean(&self.particles, &weights) * self.increment.mean
    }

    /// The weighted-mean pose right after each sampling instant: the causal (online)
    /// estimate, oldest first, starting with the initial pose.
    #[must_use]
    pub fn online_trajectory(&self) -> &[PathPoint] {
        &self.online
    }

    /// The full path of the currently most probable particle (the smoothed estimate a
    /// particle filter gives at the end of a run), oldest first.
    #[must_use]
    pub fn best_path(&self) -> Vec<PathPoint> {
        self.particles
            .get(self.best_index())
            .map_or_else(Vec::new, |p| path::collect(p.path.as_ref()))
    }

    /// The landmark map of the most probable particle from this robot's own
    /// observations (what it shares with other robots), ordered by landmark id.
    #[must_use]
    pub fn landmarks(&self) -> Vec<LandmarkMapEntry> {
        let Some(best) = self.particles.get(self.best_index()) else {
            return Vec::new();
        };
        self.slot_of_id
            .iter()
            .filter_map(|(&landmark_id, &slot)| {
                best.landmarks
                    .get(slot)?
                    .as_ref()
                    .map(|lm| LandmarkMapEntry {
                        landmark_id,
                        estimate: (**lm).clone(),
                    })
            })
            .collect()
    }

    /// The most probable particle's own landmarks fused with the external estimates of
    /// [`Self::set_external_landmarks`] (the robot's best knowledge), including landmarks
    /// known only from others. Equal to [`Self::landmarks`] without external estimates.
    #[must_use]
    pub fn fused_landmarks(&self) -> Vec<LandmarkMapEntry> {
        let Some(best) = self.particles.get(self.best_index()) else {
            return Vec::new();
        };
        let external = Shared {
            by_slot: &self.external,
            rule: self.fusion_rule,
        };
        self.slot_of_id
            .iter()
            .filter_map(|(&landmark_id, &slot)| {
                let own = best.landmarks.get(slot).and_then(|l| l.as_deref());
                external
                    .effective(own, slot, self.options.gate_mahalanobis_sq)
                    .map(|estimate| LandmarkMapEntry {
                        landmark_id,
                        estimate,
                    })
            })
            .collect()
    }
}

fn weighted_mean(particles: &[Particle], weights: &[f64]) -> Pose2 {
    let (mut x, mut y, mut s, mut c) = (0.0, 0.0, 0.0, 0.0);
    for (p, w) in particles.iter().zip(weights) {
        x += w * p.map_from_robot.x_m;
        y += w * p.map_from_robot.y_m;
        s += w * p.map_from_robot.theta_rad.sin();
        c += w * p.map_from_robot.theta_rad.cos();
    }
    Pose2::new(x, y, s.atan2(c))
}

/// Draws from N(mean, cov); the covariance may be singular (no motion).
fn sample_gaussian(mean: &Vector3<f64>, cov: &Matrix3<f64>, rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let eigen = SymmetricEigen::new(*cov);
    let mut out = *mean;
    for k in 0..3 {
        let sigma = eigen.eigenvalues[k].max(0.0).sqrt();
        if sigma > 0.0 {
            let n: f64 = StandardNormal.sample(rng);
            out += eigen.eigenvectors.column(k) * (sigma * n);
        }
    }
    out
}

/// The other robots' estimates as the particles see them.
struct Shared<'a> {
    by_slot: &'a [Option<LandmarkEstimate>],
    rule: FusionRule,
}

impl Shared<'_> {
    fn get(&self, slot: usize) -> Option<&LandmarkEstimate> {
        self.by_slot.get(slot).and_then(Option::as_ref)
    }

    /// The estimate the particle predicts with: its own fused with the external one, the
    /// own one alone when they disagree beyond the gate, or whichever exists.
    fn effective(
        &self,
        own: Option<&LandmarkEstimate>,
        slot: usize,
        gate_sq: f64,
    ) -> Option<LandmarkEstimate> {
        match (own, self.get(slot)) {
            (Some(o), Some(e)) => {
                Some(shared::fuse(o, e, self.rule, gate_sq).unwrap_or_else(|| o.clone()))
            }
            (Some(o), None) => Some(o.clone()),
            (None, Some(e)) => Some(e.clone()),
            (None, None) => None,
        }
    }
}

/// Gated log-likelihood of `z` seen from `pose` for a landmark estimate (FastSLAM 1.0's
/// weight factor).
fn predictive_log_likelihood(
    pose: &Vector3<f64>,
    lm: &LandmarkEstimate,
    z: &RangeBearing,
    q: &nalgebra::Matrix2<f64>,
    gate_sq: f64,
) -> Option<f64> {
    let pred = measurement::predict(pose, &lm.mean_m)?;
    let s = pred.h_landmark * lm.covariance_m2 * pred.h_landmark.transpose() + q;
    let nu = measurement::innovation(&z.as_vector(), &pred.z);
    measurement::gated_log_likelihood(&nu, &s, gate_sq).map(|(ll, _, _)| ll)
}

#[allow(clippy::too_many_arguments)]
fn update_particle(
    particle: &mut Particle,
    rng: &mut ChaCha8Rng,
    options: &LandmarkSlamOptions,
    increment: &MotionIncrement,
    observations: &[(usize, RangeBearing)],
    external: &Shared<'_>,
    stamp_ns: u64,
    odom_from_robot: Pose2,
) -> ParticleOutcome {
    let gate = options.gate_mahalanobis_sq;
    let (mut mu, mut sigma) = increment.predict_from(&particle.map_from_robot);
    let mut outcome = ParticleOutcome::default();
    if options.proposal == Proposal::FastSlam2 {
        // Condition the pose proposal on each observation of an already-mapped landmark in
        // turn; the weight is the product of the sequential predictive likelihoods
        // N(z; ẑ, Hx Σx Hxᵀ + Hm Σm Hmᵀ + Q).
        for (slot, z) in observations {
            let own = particle.landmarks.get(*slot).and_then(|l| l.as_deref());
            let Some(lm) = external.effective(own, *slot, gate) else {
                continue;
            };
            let Some(pred) = measurement::predict(&mu, &lm.mean_m) else {
                continue;
            };
            let q = measurement::noise_covariance(&options.measurement, z.range_m);
            let q_j = pred.h_landmark * lm.covariance_m2 * pred.h_landmark.transpose() + q;
            let s = pred.h_pose * sigma * pred.h_pose.transpose() + q_j;
            let nu = measurement::innovation(&z.as_vector(), &pred.z);
            let Some((ll, d_sq, s_inv)) = measurement::gated_log_likelihood(&nu, &s, gate) else {
                continue;
            };
            outcome.log_weight += ll;
            if d_sq > gate {
                continue;
            }
            let k = sigma * pred.h_pose.transpose() * s_inv;
            let i_kh = Matrix3::identity() - k * pred.h_pose;
            mu += k * nu;
            mu.z = normalize_angle(mu.z);
            let p = i_kh * sigma * i_kh.transpose() + k * q_j * k.transpose();
            sigma = (p + p.transpose()) * 0.5;
        }
    }
    let mut x = sample_gaussian(&mu, &sigma, rng);
    x.z = normalize_angle(x.z);
    let fastslam1 = options.proposal == Proposal::FastSlam1;
    for (slot, z) in observations {
        let q = measurement::noise_covariance(&options.measurement, z.range_m);
        // FastSLAM 1.0 weighs by the prediction from the estimate it would predict with.
        let shared_weight = external.get(*slot).is_some();
        if fastslam1 && shared_weight {
            let own = particle.landmarks.get(*slot).and_then(|l| l.as_deref());
            if let Some(ll) = external
                .effective(own, *slot, gate)
                .and_then(|lm| predictive_log_likelihood(&x, &lm, z, &q, gate))
            {
                outcome.log_weight += ll;
            }
        }
        let own_weight = fastslam1 && !shared_weight;
        if particle.landmarks.len() <= *slot {
            particle.landmarks.resize(*slot + 1, None);
        }
        let entry = &mut particle.landmarks[*slot];
        match entry {
            None => *entry = LandmarkEstimate::from_observation(&x, z, &q).map(Arc::new),
            Some(lm) => {
                let result = Arc::make_mut(lm).update(&x, z, &q, gate);
                match result {
                    EkfUpdate::Fused { log_likelihood } => {
                        if own_weight {
                            outcome.log_weight += log_likelihood;
                        }
                    }
                    EkfUpdate::Rejected { log_likelihood } => {
                        outcome.gated += 1;
                        if own_weight {
                            outcome.log_weight += log_likelihood;
                        }
                    }
                    EkfUpdate::Degenerate => {}
                }
            }
        }
    }
    particle.map_from_robot = Pose2::new(x.x, x.y, x.z);
    let point = PathPoint {
        stamp_ns,
        map_from_robot: particle.map_from_robot,
        odom_from_robot,
    };
    particle.path = Some(Arc::new(PathNode {
        point,
        parent: particle.path.take(),
    }));
    outcome
}
