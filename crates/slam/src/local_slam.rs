//! Local SLAM: a Rao-Blackwellised particle filter over a window of two overlapping active
//! sub-maps (see [`crate::particle_filter`]), emitting trajectory nodes with local poses and
//! finished, immutable sub-maps.
//!
//! Commit rule (fixed-lag smoothing): when the oldest active sub-map has received
//! `submaps.num_range_data` scans it is finished; the best particle (highest weight) then
//! decides the poses of every node since the previous commit and the content of the
//! finished sub-map, and all particles restart as copies of it (cheap: tiles are shared).
//! Committed nodes and finished sub-maps are final: global SLAM sees one consistent history.
//!
//! A motion filter processes a scan only after the robot moved or turned enough (or after a
//! while); skipped scans become nodes with `inserted: false` whose pose is the previous
//! processed node's composed with the odometry increment.

use crate::grid::InsertionModel;
use crate::matching::MatchingOptions;
use crate::motion::{GyroIntegrator, MotionModelOptions, OdometryBuffer};
use crate::particle_filter::{
    Particle, ParticleFilterOptions, StepInput, effective_sample_size, normalized_weights,
    systematic_resample,
};
use crate::pose::Pose2;
use crate::scan::{RangeScan, ScanOptions};
use crate::sensor::{GyroInput, LaserScanInput, OdometryInput, SonarInput};
use crate::submap::{Submap, SubmapIndex, SubmapOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// When a scan is processed (matched and inserted) rather than passed through.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionFilterOptions {
    pub max_distance_m: f64,
    pub max_angle_rad: f64,
    pub max_time_s: f64,
    /// A step faster than this (odometry between the scan and the last processed one, over
    /// their stamps' difference) is not motion but a stamp glitch: a burst of late messages
    /// stamped on arrival. Such a scan is passed through like an unmoved one (not matched,
    /// not inserted) and the next plausible scan is matched from the last processed one.
    /// 0 = off (the shipped value; see crates/slam/config/default.toml for why).
    pub max_angular_rate_rad_s: f64,
    pub max_speed_m_s: f64,
}

impl Default for MotionFilterOptions {
    fn default() -> Self {
        Self {
            max_distance_m: 0.1,
            max_angle_rad: 0.05,
            max_time_s: 5.0,
            max_angular_rate_rad_s: 0.0,
            max_speed_m_s: 0.0,
        }
    }
}

/// Sonar as a short-range obstacle sensor with weak evidence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SonarOptions {
    pub enabled: bool,
    /// Echoes beyond this are ignored (sonar is unreliable at range: specular reflections).
    pub max_range_m: f64,
    /// Rays spread across each cone (free space) — the echo is marked on the central one.
    pub rays_per_cone: u32,
    pub insertion: InsertionModel,
}

impl Default for SonarOptions {
    fn default() -> Self {
        Self {
            enabled: true,
            max_range_m: 3.0,
            rays_per_cone: 5,
            insertion: InsertionModel {
                hit_log_odds: 0.1,
                miss_log_odds: -0.04,
                min_log_odds: -2.0,
                max_log_odds: 2.44,
            },
        }
    }
}

/// All options of local SLAM (the `[local]` table of `config/default.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalSlamOptions {
    /// Cell side of the sub-map grids.
    pub resolution_m: f64,
    pub scan: ScanOptions,
    pub insertion: InsertionModel,
    pub submaps: SubmapOptions,
    pub motion_filter: MotionFilterOptions,
    pub motion: MotionModelOptions,
    pub matching: MatchingOptions,
    pub particles: ParticleFilterOptions,
    pub sonar: SonarOptions,
    /// Odometry samples kept for interpolation.
    pub odometry_buffer_len: u32,
}

impl Default for LocalSlamOptions {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            scan: ScanOptions::default(),
            insertion: InsertionModel::default(),
            submaps: SubmapOptions::default(),
            motion_filter: MotionFilterOptions::default(),
            motion: MotionModelOptions::default(),
            matching: MatchingOptions::default(),
            particles: ParticleFilterOptions::default(),
            sonar: SonarOptions::default(),
            odometry_buffer_len: 1000,
        }
    }
}

/// One scan's node in the local trajectory.
#[derive(Debug, Clone)]
pub struct TrajectoryNode {
    pub index: u32,
    pub stamp_ns: u64,
    /// Final (committed) local pose.
    pub local_from_robot: Pose2,
    pub scan: Arc<RangeScan>,
    /// False when the motion filter skipped the scan (pose from odometry).
    pub inserted: bool,
    /// Sub-maps the scan was inserted into.
    pub submaps: Vec<SubmapIndex>,
}

/// What one call produced: nodes committed (in index order) and sub-maps finished.
#[derive(Debug, Clone, Default)]
pub struct LocalSlamOutput {
    pub committed_nodes: Vec<TrajectoryNode>,
    pub finished_submaps: Vec<Arc<Submap>>,
}

/// A node waiting for the commit that fixes its pose.
#[derive(Debug, Clone)]
struct PendingNode {
    index: u32,
    stamp_ns: u64,
    scan: Arc<RangeScan>,
    inserted: bool,
    submaps: Vec<SubmapIndex>,
    /// Last inserted node at or before this one, and this node's pose relative to it.
    anchor: u32,
    anchor_from_robot: Pose2,
}

/// State at the last processed scan.
#[derive(Debug, Clone, Copy)]
struct Processed {
    node_index: u32,
    stamp_ns: u64,
    odom_from_robot: Option<Pose2>,
}

/// Counters for diagnostics and benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LocalSlamStats {
    pub scans: u64,
    pub processed_scans: u64,
    /// Scans passed through because their odometry step was implausibly fast
    /// ([`MotionFilterOptions::max_angular_rate_rad_s`], `max_speed_m_s`).
    pub implausible_steps: u64,
    pub resamplings: u64,
    pub commits: u64,
}

/// The local SLAM of one robot (see the module docs).
#[derive(Debug)]
pub struct LocalSlam {
    options: LocalSlamOptions,
    /// `options.matching` with the recovery window, computed once.
    recovery_matching: Option<MatchingOptions>,
    rng: ChaCha8Rng,
    particles: Vec<Particle>,
    odometry: OdometryBuffer,
    gyro: GyroIntegrator,
    last: Option<Processed>,
    /// The pose of the newest committed inserted node (anchor of later skipped nodes).
    committed_anchor: Option<(u32, Pose2)>,
    pending: Vec<PendingNode>,
    next_node_index: u32,
    next_submap_index: u32,
    stats: LocalSlamStats,
}

impl LocalSlam {
    #[must_use]
    pub fn new(options: LocalSlamOptions, seed: u64) -> Self {
        let odometry = OdometryBuffer::new(options.odometry_buffer_len as usize);
        Self {
            recovery_matching: options.matching.recovery(),
            options,
            rng: ChaCha8Rng::seed_from_u64(seed),
            particles: Vec::new(),
            odometry,
            gyro: GyroIntegrator::default(),
            last: None,
            committed_anchor: None,
            pending: Vec::new(),
            next_node_index: 0,
            next_submap_index: 0,
            stats: LocalSlamStats::default(),
        }
    }

    #[must_use]
    pub fn options(&self) -> &LocalSlamOptions {
        &self.options
    }

    #[must_use]
    pub fn stats(&self) -> LocalSlamStats {
        self.stats
    }

    /// The particles (for inspection: weights, shared tiles).
    #[must_use]
    pub fn particles(&self) -> &[Particle] {
        &self.particles
    }

    pub fn add_odometry(&mut self, odom: &OdometryInput) {
        self.odometry.push(odom);
    }

    pub fn add_gyro(&mut self, gyro: &GyroInput) {
        self.gyro.push(gyro);
    }

    /// Inserts sonar cones as weak short-range evidence into every particle's active
    /// sub-maps, at the particle's pose moved by odometry since the last processed scan.
    pub fn add_sonar(&mut self, sonar: &SonarInput) {
        let opts = &self.options.sonar;
        if !opts.enabled || self.particles.is_empty() {
            return;
        }
        let Some(last) = self.last else { return };
        let delta = match (last.odom_from_robot, self.odometry.at(sonar.stamp_ns)) {
            (Some(a), Some(b)) => a.between(&b),
            _ => Pose2::IDENTITY,
        };
        let max_range = opts.max_range_m.min(sonar.range_max_m);
        let rays = opts.rays_per_cone.max(1);
        let half = 0.5 * sonar.beam_width_rad;
        let resolution = self.options.resolution_m;
        for p in &mut self.particles {
            let local_from_robot = p.local_from_robot.compose(&delta);
            for submap in &mut p.submaps {
                let submap_from_robot = submap.local_from_submap.between(&local_from_robot);
                for &(robot_from_sonar, range_m) in &sonar.readings {
                    let r = f64::from(range_m);
                    if !r.is_finite() || r <= 0.0 || r > max_range {
                        continue;
                    }
                    let submap_from_sonar = submap_from_robot.compose(&robot_from_sonar);
                    let mut misses = Vec::with_capacity(rays as usize);
                    for k in 0..rays {
                        let a = if rays == 1 {
                            0.0
                        } else {
                            -half + 2.0 * half * f64::from(k) / f64::from(rays - 1)
                        };
                        let free = (r - resolution).max(0.0);
                        misses.push(
                            submap_from_sonar.transform_point(free * a.cos(), free * a.sin()),
                        );
                    }
                    let hit = submap_from_sonar.transform_point(r, 0.0);
                    submap.grid.insert_rays(
                        (submap_from_sonar.x_m, submap_from_sonar.y_m),
                        &[hit],
                        &misses,
                        &opts.insertion,
                    );
                }
            }
        }
    }

    /// Adds a scan. Every scan becomes exactly one node, committed in index order (possibly
    /// in a later call).
    pub fn add_scan(&mut self, input: &LaserScanInput) -> LocalSlamOutput {
        let scan = Arc::new(RangeScan::from_input(input, &self.options.scan));
        let index = self.next_node_index;
        self.next_node_index += 1;
        self.stats.scans += 1;
        let odom_now = self.odometry.at(input.stamp_ns);
        let Some(last) = self.last else {
            self.particles = (0..self.options.particles.num_particles.max(1))
                .map(|_| Particle::new(Pose2::IDENTITY))
                .collect();
            self.gyro.take(0);
            return self.process(index, scan, Pose2::IDENTITY, odom_now, true);
        };
        let delta = match (last.odom_from_robot, odom_now) {
            (Some(a), Some(b)) => a.between(&b),
            _ => Pose2::IDENTITY,
        };
        let dt_s = input.stamp_ns.saturating_sub(last.stamp_ns) as f64 * 1e-9;
        let mf = &self.options.motion_filter;
        let moved = delta.translation_norm_m() > mf.max_distance_m
            || delta.theta_rad.abs() > mf.max_angle_rad
            || dt_s > mf.max_time_s;
        let too_fast = |limit: f64, step: f64| limit > 0.0 && step > limit * dt_s;
        let implausible = moved
            && (too_fast(mf.max_angular_rate_rad_s, delta.theta_rad.abs())
                || too_fast(mf.max_speed_m_s, delta.translation_norm_m()));
        if implausible {
            self.stats.implausible_steps += 1;
            tracing::trace!(
                stamp_ns = input.stamp_ns,
                dt_s,
                dtheta_rad = delta.theta_rad,
                "scan passed through: implausibly fast odometry step"
            );
        }
        if !moved || implausible {
            let anchor = last.node_index;
            self.pending.push(PendingNode {
                index,
                stamp_ns: input.stamp_ns,
                scan,
                inserted: false,
                submaps: Vec::new(),
                anchor,
                anchor_from_robot: delta,
            });
            return LocalSlamOutput::default();
        }
        let mut delta = delta;
        if let Some(yaw) = self.gyro.take(input.stamp_ns.saturating_sub(last.stamp_ns)) {
            let w = self.options.motion.gyro_weight.clamp(0.0, 1.0);
            delta = Pose2::new(delta.x_m, delta.y_m, w * yaw + (1.0 - w) * delta.theta_rad);
        }
        self.process(index, scan, delta, odom_now, false)
    }

    fn process(
        &mut self,
        index: u32,
        scan: Arc<RangeScan>,
        delta: Pose2,
        odom_now: Option<Pose2>,
        first: bool,
    ) -> LocalSlamOutput {
        self.stats.processed_scans += 1;
        let half = (self.options.submaps.num_range_data / 2).max(1);
        let new_submap = match self.particles.first().and_then(|p| p.submaps.last()) {
            None => true,
            Some(newest) => newest.num_scans >= half,
        };
        let new_submap = new_submap.then(|| {
            let id = SubmapIndex(self.next_submap_index);
            self.next_submap_index += 1;
            id
        });
        let match_points = scan.thinned_hits(self.options.matching.voxel_size_m);
        let step = StepInput {
            node_index: index,
            delta,
            scan: &scan,
            match_points: &match_points,
            new_submap,
            resolution_m: self.options.resolution_m,
            max_extent_cells: self.options.submaps.max_extent_cells,
            motion: &self.options.motion,
            matching: &self.options.matching,
            recovery: self.recovery_matching.as_ref(),
            insertion: &self.options.insertion,
            filter: &self.options.particles,
        };
        let step_seed: u64 = self.rng.random();
        if first {
            // The first scan defines the local frame: no motion, no noise.
            let zero = MotionModelOptions {
                alpha1: 0.0,
                alpha2: 0.0,
                alpha3: 0.0,
                alpha4: 0.0,
                min_translation_sigma_m: 0.0,
                min_rotation_sigma_rad: 0.0,
                gyro_weight: 0.0,
            };
            let step = StepInput {
                motion: &zero,
                ..step
            };
            let mut rng = ChaCha8Rng::seed_from_u64(step_seed);
            for p in &mut self.particles {
                p.step(&step, &mut rng);
            }
        } else {
            self.particles
                .par_iter_mut()
                .enumerate()
                .for_each(|(i, p)| {
                    let mut rng = ChaCha8Rng::seed_from_u64(step_seed);
                    rng.set_stream(i as u64);
                    p.step(&step, &mut rng);
                });
        }
        let stamp = scan.stamp_ns;
        let submaps: Vec<SubmapIndex> = self
            .particles
            .first()
            .map(|p| p.submaps.iter().map(|s| s.id).collect())
            .unwrap_or_default();
        self.pending.push(PendingNode {
            index,
            stamp_ns: stamp,
            scan,
            inserted: true,
            submaps,
            anchor: index,
            anchor_from_robot: Pose2::IDENTITY,
        });
        self.last = Some(Processed {
            node_index: index,
            stamp_ns: stamp,
            odom_from_robot: odom_now,
        });
        self.maybe_resample();
        let finished = self
            .particles
            .first()
            .and_then(|p| p.submaps.first())
            .is_some_and(|s| s.num_scans >= self.options.submaps.num_range_data);
        if finished {
            self.commit(1)
        } else {
            LocalSlamOutput::default()
        }
    }

    fn maybe_resample(&mut self) {
        let log_w: Vec<f64> = self.particles.iter().map(|p| p.log_weight).collect();
        let w = normalized_weights(&log_w);
        let n = self.particles.len() as f64;
        if effective_sample_size(&w) >= self.options.particles.resample_threshold * n {
            // Keep the weights bounded (they are relative).
            let max = log_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            for p in &mut self.particles {
                p.log_weight -= max;
            }
            return;
        }
        let idx = systematic_resample(&w, &mut self.rng);
        let mut next: Vec<Particle> = idx.iter().map(|&i| self.particles[i].clone()).collect();
        for p in &mut next {
            p.log_weight = 0.0;
        }
        self.particles = next;
        self.stats.resamplings += 1;
    }

    fn best_index(&self) -> usize {
        let mut best = 0;
        for (i, p) in self.particles.iter().enumerate() {
            if p.log_weight > self.particles[best].log_weight {
                best = i;
            }
        }
        best
    }

    /// Commits every pending node with the best particle's path, finishes the oldest
    /// `finish` active sub-maps (all when `usize::MAX`) and collapses the filter onto the
    /// best particle.
    fn commit(&mut self, finish: usize) -> LocalSlamOutput {
        let mut out = LocalSlamOutput::default();
        if self.particles.is_empty() {
            return out;
        }
        self.stats.commits += 1;
        let mut best = self.particles[self.best_index()].clone();
        let mut poses: Vec<(u32, Pose2)> = Vec::new();
        let mut cur = best.path.as_deref();
        while let Some(n) = cur {
            poses.push((n.node_index, n.local_from_robot));
            cur = n.parent.as_deref();
        }
        poses.reverse();
        let mut anchors = self
            .committed_anchor
            .into_iter()
            .chain(poses.iter().copied())
            .collect::<Vec<_>>();
        anchors.sort_by_key(|a| a.0);
        for node in self.pending.drain(..) {
            let anchor_pose = anchors
                .binary_search_by_key(&node.anchor, |a| a.0)
                .ok()
                .map(|i| anchors[i].1)
                .unwrap_or(best.local_from_robot);
            out.committed_nodes.push(TrajectoryNode {
                index: node.index,
                stamp_ns: node.stamp_ns,
                local_from_robot: anchor_pose.compose(&node.anchor_from_robot),
                scan: node.scan,
                inserted: node.inserted,
                submaps: node.submaps,
            });
        }
        if let Some(&last) = anchors.last() {
            self.committed_anchor = Some(last);
        }
        let n_finish = finish.min(best.submaps.len());
        for mut s in best.submaps.drain(..n_finish) {
            if s.num_scans == 0 {
                continue;
            }
            s.finished = true;
            // Immutable from here on: the compact form reads back bit for bit the same.
            s.grid.freeze();
            out.finished_submaps.push(Arc::new(s));
        }
        best.path = None;
        best.log_weight = 0.0;
        let n = self.particles.len();
        self.particles = vec![best; n];
        out
    }

    /// Commits every pending node and finishes all active sub-maps. Later scans start new
    /// sub-maps in the same local frame.
    pub fn finish(&mut self) -> LocalSlamOutput {
        self.commit(usize::MAX)
    }

    /// The best particle's pose now (its last processed pose moved by odometry since).
    #[must_use]
    pub fn current_local_pose(&self) -> Pose2 {
        let Some(p) = self.particles.get(self.best_index()) else {
            return Pose2::IDENTITY;
        };
        let delta = match (
            self.last.and_then(|l| l.odom_from_robot),
            self.odometry.latest(),
        ) {
            (Some(a), Some(b)) => a.between(&b),
            _ => Pose2::IDENTITY,
        };
        p.local_from_robot.compose(&delta)
    }

    /// Snapshot of the best particle's active sub-maps (for live display).
    #[must_use]
    pub fn active_submaps(&self) -> Vec<Arc<Submap>> {
        self.particles
            .get(self.best_index())
            .map(|p| p.submaps.iter().cloned().map(Arc::new).collect())
            .unwrap_or_default()
    }
}
