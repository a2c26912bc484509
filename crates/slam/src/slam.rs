//! The top-level SLAM engine of one robot: local SLAM (particle filter over sub-maps) plus
//! global SLAM (pose graph of sub-maps and nodes with loop closures).
//!
//! Frames: local SLAM works in its `local` frame; the graph estimates `world_from_submap`
//! and `world_from_robot` for every inserted node (gauge: the first node is fixed at its
//! local pose, so `world == local` until loops are closed). Nodes skipped by the motion
//! filter are not graph variables: they keep their local relative pose to the previous
//! inserted node. New nodes enter the graph at `world_from_local · local_from_robot`, with
//! `world_from_local` taken from the newest optimised node.

use crate::grid::OccupancyGrid;
use crate::local_slam::{LocalSlam, LocalSlamOutput, TrajectoryNode};
use crate::loop_closure::{FixedRatioSampler, SubmapMatcher, search_window_for};
use crate::matching::branch_and_bound::SearchWindow;
use crate::options::SlamOptions;
use crate::pose::Pose2;
use crate::pose_graph::distance::graph_distances_m;
use crate::pose_graph::{
    Constraint, ConstraintKind, OptimizationReport, PoseGraph, RobustKernel, SolverOptions,
    VertexId, diagonal_information,
};
use crate::render::RenderCache;
use crate::sensor::{GyroInput, LaserScanInput, OdometryInput, SonarInput};
use crate::submap::{Submap, SubmapIndex};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Where a robot's finished sub-maps go when their grids leave memory, and come back
/// from: its durable store, behind a trait so the engine does no I/O itself (the agent
/// plugs in its on-disk store). The stored form is the sub-map's exact form
/// ([`crate::submap::FinishedCells`]), so a grid read back is the grid that left.
pub trait FinishedGridArchive: Send + Sync + fmt::Debug {
    /// Whether finished sub-map `id` is durably stored, so its grid may leave memory.
    fn is_stored(&self, id: SubmapIndex) -> bool;
    /// The grid of finished sub-map `id` rebuilt from the stored form
    /// ([`crate::submap::FinishedCells::to_grid`]); `None` when it cannot be read (the
    /// implementation logs why).
    fn load(&self, id: SubmapIndex) -> Option<OccupancyGrid>;
}

/// Counters of global SLAM.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlamStats {
    pub nodes: u64,
    pub inserted_nodes: u64,
    pub finished_submaps: u64,
    pub loop_closures_tried: u64,
    pub loop_closures_accepted: u64,
    /// Loop closures later deactivated by the solver's consistency check.
    pub loop_closures_rejected: u64,
    pub optimizations: u64,
    pub solver_iterations: u64,
    /// Bytes held by the loop-closure matchers' precomputed grids.
    pub matcher_bytes: u64,
    /// Loop-closure matchers built (a sub-map's again after its matcher was dropped for
    /// the cache bound: the bound's CPU cost).
    pub matchers_built: u64,
    /// Scans local SLAM passed through for an implausibly fast odometry step (stamp
    /// glitches; `local.motion_filter.max_angular_rate_rad_s`).
    pub implausible_odometry_steps: u64,
    /// Finished grids evicted to the archive, read back from it (for loop closure and for
    /// the map render), and reads that failed.
    pub grids_evicted: u64,
    pub grids_loaded: u64,
    pub grid_load_failures: u64,
}

/// Heap bytes held by one robot's SLAM, by part (see [`Slam::memory`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlamMemory {
    pub finished_submaps: u64,
    /// Finished sub-maps whose grid is in memory (the others are in the archive).
    pub finished_grids_resident: u64,
    /// Grid tiles and tile arrays of the finished sub-maps in memory.
    pub finished_grid_bytes: u64,
    /// The loop-closure matchers' precomputed grids.
    pub matcher_bytes: u64,
    /// Distinct grid tiles of the particles' active sub-maps.
    pub active_grid_bytes: u64,
    /// Trajectory records, pose-graph vertices and constraints.
    pub trajectory_bytes: u64,
}

#[derive(Debug, Clone)]
struct NodeRecord {
    stamp_ns: u64,
    local_from_robot: Pose2,
    /// Graph vertex (inserted nodes only).
    vertex: Option<VertexId>,
    /// Index into `nodes` of the last inserted node at or before this one.
    anchor: Option<usize>,
    /// The oldest sub-map this node's scan (or its anchor's) went into.
    submap: Option<SubmapIndex>,
}

#[derive(Debug)]
struct SubmapRecord {
    /// The finished sub-map in its exact form; `None` once its grid left memory for the
    /// archive (read back on demand, see [`Slam::set_finished_archive`]).
    submap: Option<Arc<Submap>>,
    local_from_submap: Pose2,
    num_scans: u32,
    /// Heap bytes of the grid (in memory or not).
    grid_bytes: usize,
    /// When the grid was last used (the eviction order; a counter, not a clock).
    grid_used: u64,
    vertex: VertexId,
    /// Built on demand, kept within `loop_closure.matcher_cache_kib` (see
    /// [`Slam::prepare_matchers`]).
    matcher: Option<SubmapMatcher>,
    /// The search round that last used the matcher.
    used_round: u64,
}

/// The SLAM engine (see the module docs).
#[derive(Debug)]
pub struct Slam {
    options: SlamOptions,
    local: LocalSlam,
    graph: PoseGraph,
    nodes: Vec<NodeRecord>,
    submaps: BTreeMap<SubmapIndex, SubmapRecord>,
    /// Node-in-sub-map constraints waiting for their sub-map to finish: (node index, sub-map).
    pending_intra: Vec<(usize, SubmapIndex)>,
    last_inserted: Option<usize>,
    /// Picks the inserted nodes that search for loop closures.
    node_sampler: FixedRatioSampler,
    world_from_local: Pose2,
    nodes_since_optimization: u32,
    loop_closures_since_optimization: u32,
    /// Loop-closure search rounds so far (the matcher cache's clock).
    search_rounds: u64,
    /// Where finished grids go beyond `grid_budget_bytes` (none: all stay in memory).
    archive: Option<Arc<dyn FinishedGridArchive>>,
    grid_budget_bytes: u64,
    grid_uses: u64,
    /// Reads from the archive (render reads included: `&self`), and reads that failed.
    grid_loads: AtomicU64,
    grid_load_failures: AtomicU64,
    stats: SlamStats,
}

impl Slam {
    #[must_use]
    pub fn new(options: SlamOptions, seed: u64) -> Self {
        let local = LocalSlam::new(options.local.clone(), seed);
        let node_sampler = FixedRatioSampler::new(options.global.loop_closure.sampling_ratio);
        Self {
            options,
            local,
            graph: PoseGraph::new(),
            nodes: Vec::new(),
            submaps: BTreeMap::new(),
            pending_intra: Vec::new(),
            last_inserted: None,
            node_sampler,
            world_from_local: Pose2::IDENTITY,
            nodes_since_optimization: 0,
            loop_closures_since_optimization: 0,
            search_rounds: 0,
            archive: None,
            grid_budget_bytes: u64::MAX,
            grid_uses: 0,
            grid_loads: AtomicU64::new(0),
            grid_load_failures: AtomicU64::new(0),
            stats: SlamStats::default(),
        }
    }

    /// The robot's durable store of its own finished sub-maps: a finished grid that is
    /// stored may leave memory, least recently used first, while those in memory hold
    /// more than `budget_bytes`; it is read back when loop closure or the map render needs
    /// it (bit for bit the grid that left: results do not depend on the budget). Without
    /// an archive every finished grid stays in memory.
    pub fn set_finished_archive(
        &mut self,
        archive: Arc<dyn FinishedGridArchive>,
        budget_bytes: u64,
    ) {
        self.archive = Some(archive);
        self.grid_budget_bytes = budget_bytes;
        self.evict_grids();
    }

    /// A finished sub-map: in memory, held by its matcher, or read back from the archive
    /// (not kept: for one use).
    fn finished_submap(&self, record: &SubmapRecord, id: SubmapIndex) -> Option<Arc<Submap>> {
        if let Some(s) = &record.submap {
            return Some(Arc::clone(s));
        }
        if let Some(m) = &record.matcher {
            return Some(Arc::clone(&m.submap));
        }
        let Some(grid) = self.archive.as_ref()?.load(id) else {
            self.grid_load_failures.fetch_add(1, Ordering::Relaxed);
            return None;
        };
        self.grid_loads.fetch_add(1, Ordering::Relaxed);
        Some(Arc::new(Submap {
            id,
            local_from_submap: record.local_from_submap,
            grid,
            num_scans: record.num_scans,
            finished: true,
        }))
    }

    /// Evicts stored grids, least recently used first, while those in memory hold more
    /// than the budget. A grid its loop-closure matcher holds stays (it would not free
    /// memory); it goes once the matcher is dropped.
    fn evict_grids(&mut self) {
        let Some(archive) = &self.archive else {
            return;
        };
        let mut held: u64 = self
            .submaps
            .values()
            .filter(|r| r.submap.is_some())
            .map(|r| r.grid_bytes as u64)
            .sum();
        if held <= self.grid_budget_bytes {
            return;
        }
        let mut order: Vec<(u64, SubmapIndex)> = self
            .submaps
            .iter()
            .filter(|(_, r)| r.submap.is_some() && r.matcher.is_none())
            .map(|(id, r)| (r.grid_used, *id))
            .collect();
        order.sort_unstable();
        for (_, id) in order {
            if held <= self.grid_budget_bytes {
                break;
            }
            if !archive.is_stored(id) {
                continue;
            }
            if let Some(r) = self.submaps.get_mut(&id)
                && r.submap.take().is_some()
            {
                held = held.saturating_sub(r.grid_bytes as u64);
                self.stats.grids_evicted += 1;
            }
        }
    }

    #[must_use]
    pub fn options(&self) -> &SlamOptions {
        &self.options
    }

    #[must_use]
    pub fn local_slam(&self) -> &LocalSlam {
        &self.local
    }

    pub fn add_odometry(&mut self, odom: &OdometryInput) {
        self.local.add_odometry(odom);
    }

    pub fn add_gyro(&mut self, gyro: &GyroInput) {
        self.local.add_gyro(gyro);
    }

    pub fn add_sonar(&mut self, sonar: &SonarInput) {
        self.local.add_sonar(sonar);
    }

    /// Feeds one scan; nodes become visible in [`Self::trajectory`] once local SLAM
    /// commits them.
    pub fn add_scan(&mut self, scan: &LaserScanInput) {
        let out = self.local.add_scan(scan);
        self.absorb(out);
    }

    /// Flushes local SLAM and runs the final optimisation.
    pub fn finish(&mut self) {
        let out = self.local.finish();
        self.absorb(out);
        let solver = self.options.global.final_solver.clone();
        self.optimize(&solver);
    }

    /// One `(stamp_ns, world_from_robot)` per committed scan, in input order.
    #[must_use]
    pub fn trajectory(&self) -> Vec<(u64, Pose2)> {
        let mut out = Vec::with_capacity(self.nodes.len());
        for node in &self.nodes {
            out.push((node.stamp_ns, self.world_from_node(node)));
        }
        out
    }

    /// Per committed scan, in [`Self::trajectory`]'s order: the oldest sub-map it (or, for
    /// a scan the motion filter skipped, the last inserted scan before it) went into.
    #[must_use]
    pub fn trajectory_submaps(&self) -> Vec<Option<SubmapIndex>> {
        self.nodes.iter().map(|n| n.submap).collect()
    }

    /// The current estimate of the robot (newest scan, not yet committed included).
    #[must_use]
    pub fn current_world_from_robot(&self) -> Pose2 {
        self.world_from_local * self.local.current_local_pose()
    }

    /// Finished sub-maps with their optimised `world_from_submap`, in index order, then the
    /// active ones at `world_from_local · local_from_submap`. Reads every evicted grid back
    /// at once (for offline tools; the agent uses [`Self::finished_submaps_from`] and
    /// [`Self::render_map`]).
    #[must_use]
    pub fn submaps(&self) -> Vec<(Arc<Submap>, Pose2)> {
        let mut out = self.finished_submaps_from(SubmapIndex(0));
        out.extend(self.active_submaps_placed());
        out
    }

    /// The active sub-maps not finished yet, at `world_from_local · local_from_submap`.
    fn active_submaps_placed(&self) -> Vec<(Arc<Submap>, Pose2)> {
        self.local
            .active_submaps()
            .into_iter()
            .filter(|s| !self.submaps.contains_key(&s.id))
            .map(|s| {
                let pose = self.world_from_local * s.local_from_submap;
                (s, pose)
            })
            .collect()
    }

    /// A finished sub-map's optimised `world_from_submap`.
    fn world_from_finished(&self, record: &SubmapRecord) -> Pose2 {
        self.graph.pose(record.vertex).unwrap_or(Pose2::IDENTITY)
    }

    /// Finished sub-maps from index `first` on with their optimised `world_from_submap`, in
    /// index order (an evicted one read back; one that cannot be read is left out).
    #[must_use]
    pub fn finished_submaps_from(&self, first: SubmapIndex) -> Vec<(Arc<Submap>, Pose2)> {
        self.submaps
            .range(first..)
            .filter_map(|(id, r)| {
                Some((self.finished_submap(r, *id)?, self.world_from_finished(r)))
            })
            .collect()
    }

    /// The global map: all sub-maps merged at their optimised poses (finished in index
    /// order, then the active ones: [`crate::render::render`] of [`Self::submaps`]); an evicted
    /// grid is read back for its turn only, so memory stays bounded.
    #[must_use]
    pub fn render_map(&self, resolution_m: f64) -> OccupancyGrid {
        // A fresh cache draws every sub-map once, in order, and keeps nothing afterwards.
        self.render_map_cached(&mut RenderCache::default(), resolution_m)
    }

    /// [`Self::render_map`] through `cache` (the explorer renders at every plan): only
    /// sub-maps finished or moved since its last call are drawn (and, evicted, read back);
    /// the same grid.
    pub fn render_map_cached(&self, cache: &mut RenderCache, resolution_m: f64) -> OccupancyGrid {
        let placed: Vec<(SubmapIndex, Pose2)> = self
            .submaps
            .iter()
            .map(|(id, r)| (*id, self.world_from_finished(r)))
            .collect();
        let grid_of = |id: SubmapIndex| {
            self.submaps
                .get(&id)
                .and_then(|r| self.finished_submap(r, id))
        };
        cache.render(
            &placed,
            grid_of,
            &self.active_submaps_placed(),
            resolution_m,
        )
    }

    #[must_use]
    pub fn stats(&self) -> SlamStats {
        let mut s = self.stats;
        s.nodes = self.nodes.len() as u64;
        s.implausible_odometry_steps = self.local.stats().implausible_steps;
        s.grids_loaded = self.grid_loads.load(Ordering::Relaxed);
        s.grid_load_failures = self.grid_load_failures.load(Ordering::Relaxed);
        s.matcher_bytes = self
            .submaps
            .values()
            .filter_map(|r| r.matcher.as_ref().map(|m| m.memory_bytes() as u64))
            .sum();
        s
    }

    /// What this SLAM holds in RAM, by part (an estimate from sizes, for soak runs).
    #[must_use]
    pub fn memory(&self) -> SlamMemory {
        let mut tiles = std::collections::BTreeMap::new();
        let mut arrays = 0usize;
        for p in self.local.particles() {
            for s in &p.submaps {
                s.grid.for_each_tile(|ptr, bytes| {
                    tiles.insert(ptr, bytes);
                });
                arrays += s.grid.tiles_array_bytes();
            }
        }
        SlamMemory {
            finished_submaps: self.submaps.len() as u64,
            finished_grids_resident: self.submaps.values().filter(|r| r.submap.is_some()).count()
                as u64,
            finished_grid_bytes: self
                .submaps
                .values()
                .filter(|r| r.submap.is_some())
                .map(|r| r.grid_bytes as u64)
                .sum(),
            matcher_bytes: self
                .submaps
                .values()
                .filter_map(|r| r.matcher.as_ref().map(|m| m.memory_bytes() as u64))
                .sum(),
            active_grid_bytes: (tiles.values().sum::<usize>() + arrays) as u64,
            trajectory_bytes: (self.nodes.capacity() * std::mem::size_of::<NodeRecord>()
                + self.graph.num_vertices() * 64
                + std::mem::size_of_val(self.graph.constraints()))
                as u64,
        }
    }

    fn world_from_node(&self, node: &NodeRecord) -> Pose2 {
        if let Some(v) = node.vertex
            && let Some(p) = self.graph.pose(v)
        {
            return p;
        }
        if let Some(a) = node.anchor
            && let Some(anchor) = self.nodes.get(a)
            && let Some(v) = anchor.vertex
            && let Some(p) = self.graph.pose(v)
        {
            return p * anchor.local_from_robot.between(&node.local_from_robot);
        }
        self.world_from_local * node.local_from_robot
    }

    fn absorb(&mut self, out: LocalSlamOutput) {
        let mut new_nodes = Vec::new();
        for node in out.committed_nodes {
            if let Some(job) = self.add_node(&node) {
                new_nodes.push(job);
            }
        }
        for submap in out.finished_submaps {
            self.add_submap(submap);
        }
        self.resolve_pending_intra();
        if !new_nodes.is_empty() {
            self.find_loop_closures(&new_nodes);
        }
        self.evict_grids();
        if self.nodes_since_optimization >= self.options.global.optimize_every_n_nodes
            && self.loop_closures_since_optimization > 0
        {
            let solver = self.options.global.solver.clone();
            self.optimize(&solver);
        }
    }

    /// Records a committed node; inserted nodes become graph vertices and are returned for
    /// loop-closure search.
    fn add_node(&mut self, node: &TrajectoryNode) -> Option<NewNode> {
        let index = self.nodes.len();
        if !node.inserted {
            let submap = self
                .last_inserted
                .and_then(|a| self.nodes.get(a))
                .and_then(|a| a.submap);
            self.nodes.push(NodeRecord {
                stamp_ns: node.stamp_ns,
                local_from_robot: node.local_from_robot,
                vertex: None,
                anchor: self.last_inserted,
                submap,
            });
            return None;
        }
        let world_from_robot = self.world_from_local * node.local_from_robot;
        // Gauge: the first inserted node is fixed.
        let fixed = self.stats.inserted_nodes == 0;
        let vertex = self.graph.add_vertex(world_from_robot, fixed);
        if let Some(prev) = self.last_inserted.and_then(|p| self.nodes.get(p))
            && let Some(prev_vertex) = prev.vertex
        {
            let g = &self.options.global;
            let constraint = Constraint {
                from: prev_vertex,
                to: vertex,
                from_from_to: prev.local_from_robot.between(&node.local_from_robot),
                information: diagonal_information(
                    g.consecutive_translation_weight,
                    g.consecutive_rotation_weight,
                ),
                kernel: RobustKernel::None,
                kind: ConstraintKind::Consecutive,
                active: true,
            };
            self.add_constraint(constraint);
        }
        self.nodes.push(NodeRecord {
            stamp_ns: node.stamp_ns,
            local_from_robot: node.local_from_robot,
            vertex: Some(vertex),
            anchor: Some(index),
            submap: node.submaps.iter().min().copied(),
        });
        self.last_inserted = Some(index);
        for s in &node.submaps {
            self.pending_intra.push((index, *s));
        }
        self.stats.inserted_nodes += 1;
        self.nodes_since_optimization += 1;
        let points = node
            .scan
            .thinned_hits(self.options.global.loop_closure.voxel_size_m);
        Some(NewNode {
            stamp_ns: node.stamp_ns,
            vertex,
            points,
            own_submaps: node.submaps.clone(),
        })
    }

    fn add_constraint(&mut self, constraint: Constraint) {
        // Constraints are built from validated poses and finite weights; a refusal would be
        // a bug upstream (non-finite local pose): drop the constraint, keep running.
        if let Err(e) = self.graph.add_constraint(constraint) {
            tracing::error!(error = %e, "pose-graph constraint refused; dropped");
        }
    }

    /// A sub-map local SLAM finished, taken in its exact form ([`Submap::into_finished`]:
    /// the grid every copy of it has).
    fn add_submap(&mut self, submap: Arc<Submap>) {
        if self.submaps.contains_key(&submap.id) {
            return;
        }
        let submap = Arc::new(Arc::unwrap_or_clone(submap).into_finished());
        let world_from_submap = self.world_from_local * submap.local_from_submap;
        let vertex = self.graph.add_vertex(world_from_submap, false);
        let id = submap.id;
        self.grid_uses += 1;
        self.submaps.insert(
            id,
            SubmapRecord {
                local_from_submap: submap.local_from_submap,
                num_scans: submap.num_scans,
                grid_bytes: submap.grid.heap_bytes(),
                grid_used: self.grid_uses,
                submap: Some(submap),
                vertex,
                matcher: None,
                used_round: 0,
            },
        );
        self.stats.finished_submaps += 1;
    }

    /// Adds node-in-sub-map constraints whose sub-map has finished (its anchor is final).
    fn resolve_pending_intra(&mut self) {
        let pending = std::mem::take(&mut self.pending_intra);
        let g = &self.options.global;
        let information = diagonal_information(
            g.intra_submap_translation_weight,
            g.intra_submap_rotation_weight,
        );
        let mut still = Vec::new();
        let mut constraints = Vec::new();
        for (node_index, submap_index) in pending {
            let Some(record) = self.submaps.get(&submap_index) else {
                still.push((node_index, submap_index));
                continue;
            };
            let Some(node) = self.nodes.get(node_index) else {
                continue;
            };
            let Some(node_vertex) = node.vertex else {
                continue;
            };
            constraints.push(Constraint {
                from: record.vertex,
                to: node_vertex,
                from_from_to: record.local_from_submap.between(&node.local_from_robot),
                information,
                kernel: RobustKernel::None,
                kind: ConstraintKind::IntraSubmap,
                active: true,
            });
        }
        self.pending_intra = still;
        for c in constraints {
            self.add_constraint(c);
        }
    }

    fn find_loop_closures(&mut self, new_nodes: &[NewNode]) {
        let lc = &self.options.global.loop_closure;
        let max_distance = lc.max_constraint_distance_m;
        let gap = lc.min_submap_index_gap;
        let per_node = lc.max_submaps_per_node as usize;
        // The relative uncertainty of a node and a sub-map grows with their distance along
        // the graph (loop closures are shortcuts): one search from the batch's newest node
        // (the batch spans a few metres).
        let horizon_m = {
            let (base, growth, cap) = (
                &lc.search_window,
                &lc.search_window_growth_per_m,
                &lc.max_search_window,
            );
            let rate = growth.linear_m.max(1e-9);
            let ang_rate = growth.angular_rad.max(1e-9);
            ((cap.linear_m - base.linear_m).max(0.0) / rate)
                .max((cap.angular_rad - base.angular_rad).max(0.0) / ang_rate)
        };
        let grows = lc.search_window_growth_per_m.linear_m > 0.0
            || lc.search_window_growth_per_m.angular_rad > 0.0;
        let distances = new_nodes
            .last()
            .filter(|_| grows)
            .map(|n| graph_distances_m(&self.graph, n.vertex, horizon_m))
            .unwrap_or_default();
        let mut jobs: Vec<(usize, SubmapIndex, Pose2, SearchWindow, f64)> = Vec::new();
        for (k, node) in new_nodes.iter().enumerate() {
            if !self.node_sampler.pulse() {
                continue;
            }
            let Some(world_from_robot) = self.graph.pose(node.vertex) else {
                continue;
            };
            let mut candidates: Vec<(f64, SubmapIndex, Pose2, SearchWindow, f64)> = Vec::new();
            for (id, record) in &self.submaps {
                // The node's own sub-maps and their neighbours are tied to it by local SLAM.
                if node
                    .own_submaps
                    .iter()
                    .any(|own| own.0.abs_diff(id.0) <= gap)
                {
                    continue;
                }
                let Some(world_from_submap) = self.graph.pose(record.vertex) else {
                    continue;
                };
                let graph_distance_m = distances
                    .get(record.vertex.0 as usize)
                    .copied()
                    .unwrap_or(f64::INFINITY);
                let (window, extra_m, min_score) = search_window_for(graph_distance_m, lc);
                let submap_from_robot = world_from_submap.between(&world_from_robot);
                let distance = submap_from_robot.translation_norm_m();
                if distance <= max_distance + extra_m {
                    candidates.push((distance, *id, submap_from_robot, window, min_score));
                }
            }
            candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            jobs.extend(
                candidates
                    .into_iter()
                    .take(per_node)
                    .map(|(_, id, pose, window, min_score)| (k, id, pose, window, min_score)),
            );
        }
        if jobs.is_empty() {
            return;
        }
        self.prepare_matchers(jobs.iter().map(|j| j.1));
        let lc = &self.options.global.loop_closure;
        let submaps = &self.submaps;
        let results: Vec<Option<(usize, SubmapIndex, Pose2)>> = jobs
            .par_iter()
            .map(|&(k, id, initial, window, min_score)| {
                let record = submaps.get(&id)?;
                let m = record.matcher.as_ref()?.match_in_window(
                    &initial,
                    &new_nodes[k].points,
                    &window,
                    min_score,
                    lc,
                );
                tracing::debug!(
                    stamp_ns = new_nodes[k].stamp_ns,
                    submap = id.0,
                    x_m = initial.x_m,
                    y_m = initial.y_m,
                    theta_rad = initial.theta_rad,
                    score = m.map(|m| m.score),
                    dx_m = m.map(|m| m.submap_from_robot.x_m - initial.x_m),
                    dy_m = m.map(|m| m.submap_from_robot.y_m - initial.y_m),
                    "loop-closure candidate"
                );
                let m = m?;
                Some((k, id, m.submap_from_robot))
            })
            .collect();
        self.stats.loop_closures_tried += jobs.len() as u64;
        let information = diagonal_information(lc.translation_weight, lc.rotation_weight);
        let kernel = lc.kernel;
        let mut constraints = Vec::new();
        for (k, id, submap_from_robot) in results.into_iter().flatten() {
            let Some(record) = self.submaps.get(&id) else {
                continue;
            };
            constraints.push(Constraint {
                from: record.vertex,
                to: new_nodes[k].vertex,
                from_from_to: submap_from_robot,
                information,
                kernel,
                kind: ConstraintKind::LoopClosure,
                active: true,
            });
        }
        self.stats.loop_closures_accepted += constraints.len() as u64;
        self.loop_closures_since_optimization += constraints.len() as u32;
        for c in constraints {
            self.add_constraint(c);
        }
    }

    /// Builds the matchers this round needs, then drops the least recently used while the
    /// built ones hold more than `loop_closure.matcher_cache_kib` (never one this round
    /// uses). A matcher (the sub-map's precomputed max grids) is a pure function of the
    /// finished sub-map, so every search gives the same result as with all matchers kept;
    /// memory no longer grows with the number of finished sub-maps. Each round needs at
    /// most `max_submaps_per_node` per sampled node, all near the robot. Deterministic: the
    /// order depends on the rounds and sub-map ids only.
    fn prepare_matchers(&mut self, needed: impl Iterator<Item = SubmapIndex>) {
        self.search_rounds += 1;
        let round = self.search_rounds;
        let lc = &self.options.global.loop_closure;
        let budget_bytes =
            usize::try_from(lc.matcher_cache_kib.saturating_mul(1024)).unwrap_or(usize::MAX);
        for id in needed {
            let Some(r) = self.submaps.get(&id) else {
                continue;
            };
            if r.matcher.is_none() {
                let Some(submap) = self.finished_submap(r, id) else {
                    tracing::warn!(
                        submap = id.0,
                        "finished sub-map not readable; no loop closure against it"
                    );
                    continue;
                };
                let matcher = SubmapMatcher::new(Arc::clone(&submap), lc);
                self.stats.matchers_built += 1;
                if let Some(r) = self.submaps.get_mut(&id) {
                    r.matcher = Some(matcher);
                    r.submap = Some(submap);
                }
            }
            self.grid_uses += 1;
            if let Some(r) = self.submaps.get_mut(&id) {
                r.used_round = round;
                r.grid_used = self.grid_uses;
            }
        }
        let mut held_bytes: usize = self
            .submaps
            .values()
            .filter_map(|r| r.matcher.as_ref().map(SubmapMatcher::memory_bytes))
            .sum();
        if held_bytes <= budget_bytes {
            return;
        }
        let mut idle: Vec<(u64, SubmapIndex)> = self
            .submaps
            .iter()
            .filter(|(_, r)| r.matcher.is_some() && r.used_round < round)
            .map(|(id, r)| (r.used_round, *id))
            .collect();
        idle.sort_unstable();
        for (_, id) in idle {
            if held_bytes <= budget_bytes {
                break;
            }
            if let Some(r) = self.submaps.get_mut(&id)
                && let Some(m) = r.matcher.take()
            {
                held_bytes = held_bytes.saturating_sub(m.memory_bytes());
            }
        }
    }

    fn optimize(&mut self, solver: &SolverOptions) {
        match self.graph.optimize(solver) {
            Ok(report) => self.after_optimization(&report),
            Err(e) => {
                tracing::error!(error = %e, "pose-graph optimisation failed; keeping the previous estimate")
            }
        }
        self.nodes_since_optimization = 0;
        self.loop_closures_since_optimization = 0;
    }

    fn after_optimization(&mut self, report: &OptimizationReport) {
        self.stats.optimizations += 1;
        self.stats.solver_iterations += u64::from(report.iterations);
        self.stats.loop_closures_rejected += report.rejected.len() as u64;
        if let Some(last) = self.last_inserted.and_then(|i| self.nodes.get(i))
            && let Some(v) = last.vertex
            && let Some(world_from_robot) = self.graph.pose(v)
        {
            self.world_from_local = world_from_robot * last.local_from_robot.inverse();
        }
        tracing::debug!(
            iterations = report.iterations,
            initial_cost = report.initial_cost,
            final_cost = report.final_cost,
            rejected = report.rejected.len(),
            "pose graph optimised"
        );
    }
}

/// An inserted node waiting for loop-closure search.
#[derive(Debug)]
struct NewNode {
    stamp_ns: u64,
    vertex: VertexId,
    points: Vec<[f32; 2]>,
    own_submaps: Vec<SubmapIndex>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::CellIndex;

    /// A finished sub-map whose grid spans `side` x `side` cells (its matcher's size
    /// grows with it).
    fn submap(id: u32, side: i32) -> Arc<Submap> {
        let mut s = Submap::new(SubmapIndex(id), Pose2::IDENTITY, 0.05, 4096);
        for k in 0..side {
            s.grid.update_log_odds(CellIndex::new(k, 0), 1.0, -5.0, 5.0);
            s.grid.update_log_odds(CellIndex::new(0, k), 1.0, -5.0, 5.0);
        }
        s.finished = true;
        Arc::new(s)
    }

    #[test]
    fn matchers_stay_within_their_byte_bound() {
        let mut options = SlamOptions::default();
        let one = SubmapMatcher::new(submap(0, 200), &options.global.loop_closure).memory_bytes();
        // Room for three matchers.
        options.global.loop_closure.matcher_cache_kib = (3 * one as u64 + 512) / 1024;
        let bound = options.global.loop_closure.matcher_cache_kib * 1024;
        let mut slam = Slam::new(options, 1);
        for id in 0..40 {
            slam.add_submap(submap(id, 200));
        }
        let bytes = |s: &Slam| s.memory().matcher_bytes;
        // A robot passing along 40 sub-maps, two at a time: never more than the bound.
        for id in 0..39 {
            slam.prepare_matchers([SubmapIndex(id), SubmapIndex(id + 1)].into_iter());
            assert!(bytes(&slam) <= bound, "{} > {bound} at {id}", bytes(&slam));
            let built = slam
                .submaps
                .values()
                .filter(|r| r.matcher.is_some())
                .count();
            assert!((2..=3).contains(&built), "{built}");
        }
        assert_eq!(slam.stats().matchers_built, 40);
        // The most recently used are the ones kept; going back rebuilds the dropped ones.
        slam.prepare_matchers([SubmapIndex(38)].into_iter());
        assert_eq!(slam.stats().matchers_built, 40);
        slam.prepare_matchers([SubmapIndex(0), SubmapIndex(1)].into_iter());
        assert_eq!(slam.stats().matchers_built, 42);
        assert!(bytes(&slam) <= bound);
        // One round needing more than the bound keeps all it needs (and only those).
        slam.prepare_matchers((10..16).map(SubmapIndex));
        let kept: Vec<u32> = slam
            .submaps
            .iter()
            .filter(|(_, r)| r.matcher.is_some())
            .map(|(id, _)| id.0)
            .collect();
        assert_eq!(kept, (10..16).collect::<Vec<_>>());
    }

    /// An archive in memory holding the exact form of what it was given.
    #[derive(Debug, Default)]
    struct Archive {
        stored: std::sync::Mutex<BTreeMap<SubmapIndex, crate::submap::FinishedCells>>,
        loads: AtomicU64,
    }

    impl FinishedGridArchive for Archive {
        fn is_stored(&self, id: SubmapIndex) -> bool {
            self.stored.lock().is_ok_and(|m| m.contains_key(&id))
        }
        fn load(&self, id: SubmapIndex) -> Option<OccupancyGrid> {
            self.loads.fetch_add(1, Ordering::Relaxed);
            Some(self.stored.lock().ok()?.get(&id)?.to_grid())
        }
    }

    #[test]
    fn finished_grids_leave_memory_within_the_budget_and_come_back_exact() {
        let mut slam = Slam::new(SlamOptions::default(), 1);
        for id in 0..12 {
            slam.add_submap(submap(id, 150 + 10 * i32::try_from(id).unwrap()));
        }
        let before = slam.render_map(0.05);
        let one = slam.memory().finished_grid_bytes / 12;
        let archive = Arc::new(Archive::default());
        // Only 0..8 are stored: the others must stay whatever the budget.
        for (id, r) in &slam.submaps {
            if id.0 < 8 {
                let cells = crate::submap::FinishedCells::of_grid(&r.submap.as_ref().unwrap().grid)
                    .unwrap();
                archive.stored.lock().unwrap().insert(*id, cells);
            }
        }
        slam.set_finished_archive(
            Arc::clone(&archive) as Arc<dyn FinishedGridArchive>,
            3 * one,
        );
        let m = slam.memory();
        assert_eq!(m.finished_grids_resident, 4, "the 4 not stored stay");
        assert_eq!(slam.stats().grids_evicted, 8);
        // The render reads the evicted grids back and keeps none of them.
        let after = slam.render_map(0.05);
        assert_eq!(archive.loads.load(Ordering::Relaxed), 8);
        assert_eq!(slam.memory().finished_grids_resident, 4);
        let b = before.bounds();
        assert_eq!(after.bounds(), b);
        for y in b.min.y..=b.max.y {
            for x in b.min.x..=b.max.x {
                let c = CellIndex::new(x, y);
                assert_eq!(after.log_odds(c).to_bits(), before.log_odds(c).to_bits());
            }
        }
        // A matcher needs its grid: read back, built, and the grid stays while it is used.
        slam.prepare_matchers([SubmapIndex(2)].into_iter());
        assert_eq!(slam.stats().grids_loaded, 9);
        assert!(slam.submaps[&SubmapIndex(2)].submap.is_some());
        assert_eq!(slam.finished_submaps_from(SubmapIndex(10)).len(), 2);
    }
}
