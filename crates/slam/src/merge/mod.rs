//! Multi-robot merge: finished sub-maps of several robots, whose start poses relative to
//! each other are unknown, become one pose graph and one global map with a version digest
//! every node can agree on.
//!
//! [`MapMerger`] holds the sub-maps (each prepared once for matching, [`matcher`]) and each
//! robot's intra-robot constraints. [`MapMerger::update`] spends a budget of inter-robot
//! matches on pending sub-map pairs of different robots (in key order: deterministic), then
//! re-runs pairwise consistency maximisation per robot pair ([`pcm`], [`clique`]), the
//! global pose graph ([`graph`]) and the version ([`version`]). A pair's match is a pure
//! function of the two sub-maps, PCM and the graph are built from sorted inputs: once every
//! pair has been tried, digest and poses depend only on the set of sub-maps and
//! constraints, not on the order they arrived in. The operator can reject an inter-robot
//! constraint by id (it stays out, the version changes) and un-reject it.
//!
//! Pure: no I/O, no clock, no randomness.

pub mod cache;
pub mod clique;
pub mod graph;
pub mod matcher;
pub mod options;
pub mod pcm;
pub mod triangle;
pub mod types;
pub mod version;

pub use cache::{MatchCache, PairHashes};
pub use options::MergeOptions;
pub use types::{
    InterConstraint, InterConstraintId, InterStatus, IntraConstraint, MergeSubmap, RobotId,
    SubmapKey, chain_constraints,
};
pub use version::{MapVersion, submap_content_hash};

use crate::grid::OccupancyGrid;
use crate::pose::Pose2;
use crate::pose_graph::PoseGraphError;
use crate::render;
use crate::submap::{Submap, SubmapIndex};
use graph::{GlobalSolution, GraphInter};
use matcher::{PairMatch, PreparedSubmap};
use pcm::PcmCandidate;
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// Errors of the merge's inputs.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error("sub-map {0} arrived again with a different content hash (sub-maps are immutable)")]
    ConflictingSubmap(SubmapKey),
    #[error("intra-robot constraint {from}->{to} joins a sub-map to itself")]
    SelfConstraint { from: SubmapKey, to: SubmapKey },
    #[error("intra-robot constraint {from}->{to} is not finite")]
    NonFinite { from: SubmapKey, to: SubmapKey },
    #[error(
        "inter-robot constraint {0} must join sub-maps of two robots (a < b) with a finite pose and score"
    )]
    BadInterMatch(InterConstraintId),
    #[error("no inter-robot constraint {0}")]
    UnknownConstraint(InterConstraintId),
    #[error(transparent)]
    Options(#[from] options::MergeOptionsError),
    #[error("global pose graph: {0}")]
    Graph(#[from] PoseGraphError),
}

#[derive(Debug, Clone)]
struct Entry {
    submap: MergeSubmap,
    /// `None`: too little structure to match (still part of the map and the graph).
    prepared: Option<PreparedSubmap>,
}

/// The content hashes of a pair's two sub-maps (the match cache's key).
fn pair_hashes(submaps: &BTreeMap<SubmapKey, Entry>, id: &InterConstraintId) -> Option<PairHashes> {
    let a = submaps.get(&id.a)?;
    let b = submaps.get(&id.b)?;
    Some((a.submap.content_hash, b.submap.content_hash))
}

/// What one [`MapMerger::update`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MergeUpdate {
    pub pairs_tried: usize,
    pub matches_found: usize,
    pub pairs_pending: usize,
    pub version_changed: bool,
}

/// Counters since creation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MergeStats {
    pub submaps: usize,
    pub pairs_tried: u64,
    /// Of those, answered by the match cache (not matched again).
    pub pairs_from_cache: u64,
    pub matches_found: u64,
    pub accepted: usize,
    pub rejected_by_consistency: usize,
    pub rejected_by_graph: usize,
    pub rejected_by_operator: usize,
    pub solves: u64,
    /// Heap bytes of the matching data (coarse max grids and point clouds).
    pub matcher_bytes: usize,
    /// Heap bytes of the sub-maps' grids (tiles and tile arrays).
    pub grid_bytes: usize,
}

/// The multi-robot merge (see the module docs).
#[derive(Debug, Clone)]
pub struct MapMerger {
    options: MergeOptions,
    submaps: BTreeMap<SubmapKey, Entry>,
    intra: BTreeMap<(SubmapKey, SubmapKey), IntraConstraint>,
    /// Pairs `(a, b)`, `a < b`, of different robots, not yet matched.
    pending: BTreeSet<InterConstraintId>,
    /// Every match found (whatever its status).
    matches: BTreeMap<InterConstraintId, PairMatch>,
    operator_rejected: BTreeSet<InterConstraintId>,
    status: BTreeMap<InterConstraintId, InterStatus>,
    solution: GlobalSolution,
    version: MapVersion,
    dirty: bool,
    stats: MergeStats,
    /// Every pair's matching result by content (see [`cache`]); kept only when asked for
    /// (it grows with the number of pairs tried).
    cache: Option<MatchCache>,
}

impl MapMerger {
    /// A merger with validated options.
    pub fn new(options: MergeOptions) -> Result<Self, MergeError> {
        options.validate()?;
        let mut merger = Self {
            options,
            submaps: BTreeMap::new(),
            intra: BTreeMap::new(),
            pending: BTreeSet::new(),
            matches: BTreeMap::new(),
            operator_rejected: BTreeSet::new(),
            status: BTreeMap::new(),
            solution: GlobalSolution::default(),
            version: MapVersion::default(),
            dirty: true,
            stats: MergeStats::default(),
            cache: None,
        };
        merger.version.digest = merger.digest();
        Ok(merger)
    }

    #[must_use]
    pub fn options(&self) -> &MergeOptions {
        &self.options
    }

    /// Adds a finished sub-map; the same sub-map again is ignored, a different one under the
    /// same key is an error. Queues its pairs with every other robot's sub-maps.
    pub fn add_submap(&mut self, submap: MergeSubmap) -> Result<(), MergeError> {
        if let Some(existing) = self.submaps.get(&submap.key) {
            if existing.submap.content_hash == submap.content_hash {
                return Ok(());
            }
            return Err(MergeError::ConflictingSubmap(submap.key));
        }
        let key = submap.key;
        let stride = self.options.matching.submap_stride;
        let prepared = if key.index.0.is_multiple_of(stride) {
            PreparedSubmap::new(Arc::clone(&submap.submap), &self.options.matching)
        } else {
            None
        };
        if prepared.is_some() {
            for (other, entry) in &self.submaps {
                if other.robot != key.robot && entry.prepared.is_some() {
                    let (a, b) = if *other < key {
                        (*other, key)
                    } else {
                        (key, *other)
                    };
                    self.pending.insert(InterConstraintId { a, b });
                }
            }
        }
        self.submaps.insert(key, Entry { submap, prepared });
        self.dirty = true;
        Ok(())
    }

    /// Adds (or replaces: the robot re-optimised its own graph) an intra-robot constraint.
    pub fn add_intra_constraint(&mut self, c: IntraConstraint) -> Result<(), MergeError> {
        let (from, to) = (c.from_key(), c.to_key());
        if from == to {
            return Err(MergeError::SelfConstraint { from, to });
        }
        let m = &c.from_from_to;
        let finite = m.x_m.is_finite()
            && m.y_m.is_finite()
            && m.theta_rad.is_finite()
            && c.information.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(MergeError::NonFinite { from, to });
        }
        if self.intra.get(&(from, to)) != Some(&c) {
            self.intra.insert((from, to), c);
            self.dirty = true;
        }
        Ok(())
    }

    /// Tries up to `max_matches` pending pairs (key order, matched in parallel, results in
    /// order), then, if anything changed, re-solves consistency, graph and version.
    pub fn update(&mut self, max_matches: usize) -> Result<MergeUpdate, MergeError> {
        let mut jobs = Vec::with_capacity(max_matches.min(self.pending.len()));
        let mut results: Vec<(InterConstraintId, Option<PairMatch>)> = Vec::new();
        while jobs.len() < max_matches {
            let Some(id) = self.pending.pop_first() else {
                break;
            };
            let known = self.cache.as_ref().and_then(|c| {
                pair_hashes(&self.submaps, &id).and_then(|h| c.results.get(&h).copied())
            });
            match known {
                Some(known) => results.push((id, known)),
                None => jobs.push(id),
            }
        }
        let cached = results.len();
        let submaps = &self.submaps;
        let matching = &self.options.matching;
        let matched: Vec<(InterConstraintId, Option<PairMatch>)> = jobs
            .par_iter()
            .map(|id| {
                let a = submaps.get(&id.a).and_then(|e| e.prepared.as_ref());
                let b = submaps.get(&id.b).and_then(|e| e.prepared.as_ref());
                let m = match (a, b) {
                    (Some(a), Some(b)) => matcher::match_pair(a, b, matching),
                    _ => None,
                };
                (*id, m)
            })
            .collect();
        if let Some(cache) = &mut self.cache {
            for (id, m) in &matched {
                if let Some(h) = pair_hashes(&self.submaps, id) {
                    cache.results.insert(h, *m);
                }
            }
        }
        results.extend(matched);
        results.sort_by_key(|(id, _)| *id);
        let mut found = 0;
        for (id, m) in results {
            if let Some(m) = m {
                self.matches.insert(id, m);
                found += 1;
            }
        }
        self.stats.pairs_tried += (jobs.len() + cached) as u64;
        self.stats.pairs_from_cache += cached as u64;
        self.stats.matches_found += found as u64;
        if found > 0 {
            self.dirty = true;
        }
        let before = self.version.digest;
        if self.dirty {
            self.solve()?;
        }
        Ok(MergeUpdate {
            pairs_tried: jobs.len() + cached,
            matches_found: found,
            pairs_pending: self.pending.len(),
            version_changed: self.version.digest != before,
        })
    }

    /// An inter-robot constraint from another source (robots that saw each other, an
    /// operator's alignment, a replayed decision): it goes through the same consistency
    /// checks as the matcher's. `score` weighs it in ties (0..1). Replaces a match of the
    /// same pair. `id.a` and `id.b` must be of different robots, `a < b`.
    pub fn add_inter_match(
        &mut self,
        id: InterConstraintId,
        a_from_b: Pose2,
        score: f64,
    ) -> Result<(), MergeError> {
        let finite = a_from_b.x_m.is_finite()
            && a_from_b.y_m.is_finite()
            && a_from_b.theta_rad.is_finite()
            && score.is_finite();
        if id.a >= id.b || id.a.robot == id.b.robot || !finite {
            return Err(MergeError::BadInterMatch(id));
        }
        self.pending.remove(&id);
        self.matches.insert(
            id,
            PairMatch {
                a_from_b,
                score,
                reverse_score: score,
            },
        );
        self.dirty = true;
        Ok(())
    }

    /// From now on, keep every pair's matching result by content ([`Self::match_cache`]).
    pub fn keep_match_cache(&mut self) {
        if self.cache.is_none() {
            self.cache = Some(MatchCache::new(self.options.matching.clone()));
        }
    }

    /// The matching results kept since [`Self::keep_match_cache`] (and those preloaded).
    #[must_use]
    pub fn match_cache(&self) -> Option<&MatchCache> {
        self.cache.as_ref()
    }

    /// Adds known results (e.g. a previous run's) and keeps the cache from now on: pairs
    /// they cover are answered without matching. Ignored, returning `false`, when they were
    /// found with other matching options.
    pub fn preload_match_cache(&mut self, cache: MatchCache) -> bool {
        if cache.matching != self.options.matching {
            return false;
        }
        self.keep_match_cache();
        if let Some(own) = &mut self.cache {
            own.results.extend(cache.results);
        }
        true
    }

    /// Pairs not yet matched.
    #[must_use]
    pub fn pending_pairs(&self) -> usize {
        self.pending.len()
    }

    /// Every inter-robot constraint found, in id order, with its status.
    #[must_use]
    pub fn inter_constraints(&self) -> Vec<InterConstraint> {
        self.matches
            .iter()
            .map(|(id, m)| InterConstraint {
                id: *id,
                a_from_b: m.a_from_b,
                score: m.score,
                reverse_score: m.reverse_score,
                status: self
                    .status
                    .get(id)
                    .copied()
                    .unwrap_or(InterStatus::RejectedByConsistency),
            })
            .collect()
    }

    /// The operator rejects a constraint: it stays out of the graph until un-rejected.
    /// The new version is computed at once.
    pub fn reject(&mut self, id: InterConstraintId) -> Result<(), MergeError> {
        if !self.matches.contains_key(&id) {
            return Err(MergeError::UnknownConstraint(id));
        }
        if self.operator_rejected.insert(id) {
            self.dirty = true;
            self.solve()?;
        }
        Ok(())
    }

    /// Lifts an operator rejection (the constraint goes back through consistency checks).
    pub fn unreject(&mut self, id: InterConstraintId) -> Result<(), MergeError> {
        if !self.matches.contains_key(&id) {
            return Err(MergeError::UnknownConstraint(id));
        }
        if self.operator_rejected.remove(&id) {
            self.dirty = true;
            self.solve()?;
        }
        Ok(())
    }

    #[must_use]
    pub fn version(&self) -> MapVersion {
        self.version
    }

    /// Every sub-map's optimised pose in its component's frame (as of the last update).
    #[must_use]
    pub fn world_from_submap(&self) -> &BTreeMap<SubmapKey, Pose2> {
        &self.solution.world_from_submap
    }

    /// The anchor (smallest key) of each sub-map's component; sub-maps sharing an anchor
    /// share a frame. The global frame is the component of the smallest key overall.
    #[must_use]
    pub fn anchor_of(&self) -> &BTreeMap<SubmapKey, SubmapKey> {
        &self.solution.anchor_of
    }

    /// The component of the lowest robot's first sub-map (the global frame).
    #[must_use]
    pub fn main_anchor(&self) -> Option<SubmapKey> {
        self.submaps.keys().next().copied()
    }

    /// `world_from_robot_frame` of a robot: the transform from its own frame into its
    /// component's frame, taken at its lowest-index sub-map in that component.
    #[must_use]
    pub fn world_from_robot(&self, robot: RobotId) -> Option<(SubmapKey, Pose2)> {
        let (key, entry) = self.submaps.iter().find(|(k, _)| k.robot == robot)?;
        let world = self.solution.world_from_submap.get(key)?;
        let anchor = self.solution.anchor_of.get(key)?;
        Some((*anchor, *world * entry.submap.robot_from_submap.inverse()))
    }

    /// The global map: the main component's sub-maps at their optimised poses.
    #[must_use]
    pub fn render_main(&self, resolution_m: f64) -> OccupancyGrid {
        let main = self.main_anchor();
        let placed: Vec<(Arc<Submap>, Pose2)> = self
            .submaps
            .iter()
            .filter(|(k, _)| self.solution.anchor_of.get(k).copied() == main)
            .filter_map(|(k, e)| {
                let pose = self.solution.world_from_submap.get(k)?;
                Some((Arc::clone(&e.submap.submap), *pose))
            })
            .collect();
        render::render(&placed, resolution_m)
    }

    #[must_use]
    pub fn stats(&self) -> MergeStats {
        let mut s = self.stats;
        s.submaps = self.submaps.len();
        let count = |st: InterStatus| self.status.values().filter(|v| **v == st).count();
        s.accepted = count(InterStatus::Accepted);
        s.rejected_by_consistency = count(InterStatus::RejectedByConsistency);
        s.rejected_by_graph = count(InterStatus::RejectedByGraph);
        s.rejected_by_operator = count(InterStatus::RejectedByOperator);
        s.matcher_bytes = self
            .submaps
            .values()
            .filter_map(|e| e.prepared.as_ref().map(PreparedSubmap::memory_bytes))
            .sum();
        s.grid_bytes = self
            .submaps
            .values()
            .map(|e| e.submap.submap.grid.heap_bytes())
            .sum();
        s
    }

    /// Consistency per robot pair, the graph, the version.
    fn solve(&mut self) -> Result<(), MergeError> {
        self.stats.solves += 1;
        let mut status = BTreeMap::new();
        // Candidates per robot pair, in id order.
        let mut by_pair: BTreeMap<(RobotId, RobotId), Vec<PcmCandidate>> = BTreeMap::new();
        for (id, m) in &self.matches {
            if self.operator_rejected.contains(id) {
                status.insert(*id, InterStatus::RejectedByOperator);
                continue;
            }
            let (Some(a), Some(b)) = (self.submaps.get(&id.a), self.submaps.get(&id.b)) else {
                continue;
            };
            by_pair
                .entry((id.a.robot, id.b.robot))
                .or_default()
                .push(PcmCandidate {
                    id: *id,
                    a_from_b: m.a_from_b,
                    score: m.score,
                    robot_from_a: a.submap.robot_from_submap,
                    robot_from_b: b.submap.robot_from_submap,
                });
        }
        let mut accepted: Vec<GraphInter> = Vec::new();
        // Per joined robot pair its best accepted match; per pair without a trusted set
        // its candidates (checked through a third robot below).
        let mut joined: BTreeMap<(RobotId, RobotId), PcmCandidate> = BTreeMap::new();
        let mut lone: BTreeMap<(RobotId, RobotId), Vec<PcmCandidate>> = BTreeMap::new();
        for (robots, candidates) in &by_pair {
            let keep = pcm::maximum_consistent_set(
                candidates,
                &self.options.matching,
                &self.options.consistency,
            );
            if keep.is_empty() {
                lone.insert(*robots, candidates.clone());
            }
            for (i, c) in candidates.iter().enumerate() {
                if keep.contains(&i) {
                    accepted.push(GraphInter {
                        id: c.id,
                        a_from_b: c.a_from_b,
                        score: c.score,
                    });
                    let best = joined.entry(*robots).or_insert(*c);
                    if c.score > best.score {
                        *best = *c;
                    }
                } else {
                    status.insert(c.id, InterStatus::RejectedByConsistency);
                }
            }
        }
        let through_third = triangle::accepted_through_third_robot(
            &joined,
            &lone,
            &self.options.matching,
            &self.options.consistency,
        );
        for c in lone.values().flatten() {
            if through_third.contains(&c.id) {
                status.remove(&c.id);
                accepted.push(GraphInter {
                    id: c.id,
                    a_from_b: c.a_from_b,
                    score: c.score,
                });
            }
        }
        accepted.sort_by_key(|x| x.id);
        let robot_from_submap: BTreeMap<SubmapKey, Pose2> = self
            .submaps
            .iter()
            .map(|(k, e)| (*k, e.submap.robot_from_submap))
            .collect();
        let intra: Vec<IntraConstraint> = self.intra.values().copied().collect();
        let solution = graph::solve(
            &robot_from_submap,
            &intra,
            &accepted,
            &self.options.matching,
            &self.options.graph,
        )?;
        for c in &accepted {
            let s = if solution.rejected_by_graph.contains(&c.id) {
                InterStatus::RejectedByGraph
            } else {
                InterStatus::Accepted
            };
            status.insert(c.id, s);
        }
        self.status = status;
        self.solution = solution;
        self.dirty = false;
        let digest = self.digest();
        if digest != self.version.digest {
            self.version = MapVersion {
                number: self.version.number + 1,
                digest,
            };
        }
        Ok(())
    }

    fn digest(&self) -> [u8; 32] {
        let accepted: Vec<(&InterConstraintId, &Pose2)> = self
            .matches
            .iter()
            .filter(|(id, _)| self.status.get(id) == Some(&InterStatus::Accepted))
            .map(|(id, m)| (id, &m.a_from_b))
            .collect();
        version::map_digest(
            self.submaps
                .iter()
                .map(|(k, e)| (k, &e.submap.content_hash)),
            self.intra.values(),
            accepted.into_iter(),
            self.operator_rejected.iter(),
        )
    }
}

/// Convenience for robots running [`crate::slam::Slam`]: the finished sub-maps it reports
/// (optimised poses in its own frame) as merge inputs plus their consecutive chain.
#[must_use]
pub fn robot_inputs(
    robot: RobotId,
    finished: &[(Arc<Submap>, Pose2)],
    chain_information: crate::pose_graph::Mat3,
) -> (Vec<MergeSubmap>, Vec<IntraConstraint>) {
    let submaps: Vec<MergeSubmap> = finished
        .iter()
        .filter(|(s, _)| s.finished)
        .map(|(s, pose)| MergeSubmap {
            key: SubmapKey { robot, index: s.id },
            robot_from_submap: *pose,
            submap: Arc::clone(s),
            content_hash: submap_content_hash(pose, s),
        })
        .collect();
    let poses: Vec<(SubmapIndex, Pose2)> = submaps
        .iter()
        .map(|m| (m.key.index, m.robot_from_submap))
        .collect();
    let chain = chain_constraints(robot, &poses, chain_information);
    (submaps, chain)
}
