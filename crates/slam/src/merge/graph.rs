//! The one pose graph over all robots' sub-maps.
//!
//! Vertices are sub-maps in key order; edges are the intra-robot constraints and the
//! accepted inter-robot constraints, in id order. Connected components are computed over
//! those edges; each component's smallest key is its anchor, fixed at its
//! `robot_from_submap` (the component holding the lowest robot's first sub-map therefore
//! lives in that robot's frame: the global frame). Initial estimates flood each component
//! from its anchor, through intra-robot edges first and, when those run out, through the
//! highest-scoring inter-robot edge into a robot not yet placed. The graph is solved with
//! the crate's sparse Levenberg-Marquardt; inter-robot constraints carry a robust kernel
//! and those whose error stays above `outlier_squared_error` are dropped and the graph is
//! rebuilt (components included) and solved again. Everything is built from sorted inputs,
//! so the poses are a function of the inputs, not of arrival order.

use super::options::{GlobalGraphOptions, InterMatchOptions};
use super::types::{InterConstraintId, IntraConstraint, SubmapKey};
use crate::pose::Pose2;
use crate::pose_graph::{
    Constraint, ConstraintKind, OptimizationReport, PoseGraph, PoseGraphError, RobustKernel,
    SolverOptions, VertexId, diagonal_information, factor,
};
use std::collections::{BTreeMap, BTreeSet, VecDeque};

/// An inter-robot constraint as the graph uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraphInter {
    pub id: InterConstraintId,
    pub a_from_b: Pose2,
    pub score: f64,
}

/// The optimised global poses.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GlobalSolution {
    /// Every sub-map's pose in its component's frame.
    pub world_from_submap: BTreeMap<SubmapKey, Pose2>,
    /// The anchor (smallest key) of every sub-map's component.
    pub anchor_of: BTreeMap<SubmapKey, SubmapKey>,
    /// Inter-robot constraints the optimised graph disagreed with (dropped).
    pub rejected_by_graph: BTreeSet<InterConstraintId>,
    /// Solver reports, one per solve.
    pub reports: Vec<OptimizationReport>,
}

/// Builds and solves the graph (see the module docs). Inputs must be sorted (`BTreeMap`s
/// and id-ordered slices); intra constraints whose ends are missing are skipped.
pub fn solve(
    robot_from_submap: &BTreeMap<SubmapKey, Pose2>,
    intra: &[IntraConstraint],
    inter: &[GraphInter],
    matching: &InterMatchOptions,
    options: &GlobalGraphOptions,
) -> Result<GlobalSolution, PoseGraphError> {
    let mut rejected: BTreeSet<InterConstraintId> = BTreeSet::new();
    let mut reports = Vec::new();
    let solver = SolverOptions {
        outlier_squared_error: 0.0,
        ..options.solver.clone()
    };
    let inter_information = diagonal_information(
        1.0 / matching.translation_sigma_m.powi(2),
        1.0 / matching.rotation_sigma_rad.powi(2),
    );
    for round in 0..=options.solver.max_rejection_rounds {
        let kept: Vec<GraphInter> = inter
            .iter()
            .filter(|c| !rejected.contains(&c.id))
            .copied()
            .collect();
        let built = build(
            robot_from_submap,
            intra,
            &kept,
            inter_information,
            options.inter_kernel,
        )?;
        let mut graph = built.graph;
        reports.push(graph.optimize(&solver)?);
        let mut newly = Vec::new();
        if options.solver.outlier_squared_error > 0.0 && round < options.solver.max_rejection_rounds
        {
            for (id, constraint) in &built.inter_constraints {
                let (Some(a), Some(b)) = (graph.pose(constraint.from), graph.pose(constraint.to))
                else {
                    continue;
                };
                let s = factor::squared_mahalanobis(
                    &factor::residual(&a, &b, &constraint.from_from_to),
                    &constraint.information,
                );
                if s > options.solver.outlier_squared_error {
                    newly.push(*id);
                }
            }
        }
        if newly.is_empty() {
            let world_from_submap = built
                .vertex_of
                .iter()
                .map(|(k, v)| (*k, graph.pose(*v).unwrap_or(Pose2::IDENTITY)))
                .collect();
            return Ok(GlobalSolution {
                world_from_submap,
                anchor_of: built.anchor_of,
                rejected_by_graph: rejected,
                reports,
            });
        }
        rejected.extend(newly);
    }
    // Unreachable in practice: the last round never rejects. Keep the gauge-safe answer.
    Err(PoseGraphError::LinearAlgebra(
        "rejection rounds exhausted".to_owned(),
    ))
}

struct Built {
    graph: PoseGraph,
    vertex_of: BTreeMap<SubmapKey, VertexId>,
    anchor_of: BTreeMap<SubmapKey, SubmapKey>,
    inter_constraints: Vec<(InterConstraintId, Constraint)>,
}

/// Undirected adjacency entry: neighbour, pose of the neighbour in this vertex's frame.
#[derive(Debug, Clone, Copy)]
struct Edge {
    to: usize,
    this_from_other: Pose2,
}

fn build(
    robot_from_submap: &BTreeMap<SubmapKey, Pose2>,
    intra: &[IntraConstraint],
    inter: &[GraphInter],
    inter_information: crate::pose_graph::Mat3,
    inter_kernel: RobustKernel,
) -> Result<Built, PoseGraphError> {
    let keys: Vec<SubmapKey> = robot_from_submap.keys().copied().collect();
    let index_of: BTreeMap<SubmapKey, usize> =
        keys.iter().enumerate().map(|(i, k)| (*k, i)).collect();
    let n = keys.len();
    let mut intra_adj: Vec<Vec<Edge>> = vec![Vec::new(); n];
    let mut intra_used: Vec<(usize, usize, &IntraConstraint)> = Vec::new();
    for c in intra {
        let (Some(&i), Some(&j)) = (index_of.get(&c.from_key()), index_of.get(&c.to_key())) else {
            continue;
        };
        if i == j {
            continue;
        }
        intra_adj[i].push(Edge {
            to: j,
            this_from_other: c.from_from_to,
        });
        intra_adj[j].push(Edge {
            to: i,
            this_from_other: c.from_from_to.inverse(),
        });
        intra_used.push((i, j, c));
    }
    let mut inter_used: Vec<(usize, usize, &GraphInter)> = Vec::new();
    for c in inter {
        if let (Some(&i), Some(&j)) = (index_of.get(&c.id.a), index_of.get(&c.id.b))
            && i != j
        {
            inter_used.push((i, j, c));
        }
    }

    // Components (union-find over every edge), anchors = smallest key = smallest index.
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let pairs = intra_used
        .iter()
        .map(|(i, j, _)| (*i, *j))
        .chain(inter_used.iter().map(|(i, j, _)| (*i, *j)));
    for (i, j) in pairs {
        let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
        if ri != rj {
            // Keep the smaller index as the root: the root is the component's anchor.
            let (lo, hi) = (ri.min(rj), ri.max(rj));
            parent[hi] = lo;
        }
    }
    let anchor: Vec<usize> = (0..n).map(|i| find(&mut parent, i)).collect();

    // Initial estimates.
    let mut pose: Vec<Option<Pose2>> = vec![None; n];
    for root in 0..n {
        if anchor[root] != root {
            continue;
        }
        pose[root] = robot_from_submap.get(&keys[root]).copied();
        let mut queue = VecDeque::from([root]);
        loop {
            while let Some(v) = queue.pop_front() {
                let Some(pv) = pose[v] else { continue };
                for e in &intra_adj[v] {
                    if pose[e.to].is_none() {
                        pose[e.to] = Some(pv * e.this_from_other);
                        queue.push_back(e.to);
                    }
                }
            }
            // The best inter-robot edge from a placed vertex to an unplaced one.
            let mut best: Option<(f64, usize, Pose2)> = None;
            for &(i, j, c) in &inter_used {
                let step = match (pose[i], pose[j]) {
                    (Some(pi), None) => Some((j, pi * c.a_from_b)),
                    (None, Some(pj)) => Some((i, pj * c.a_from_b.inverse())),
                    _ => None,
                };
                if let Some((to, p)) = step
                    && best.is_none_or(|(s, _, _)| c.score > s)
                {
                    best = Some((c.score, to, p));
                }
            }
            let Some((_, to, p)) = best else { break };
            pose[to] = Some(p);
            queue.push_back(to);
        }
    }

    let mut graph = PoseGraph::new();
    let mut vertex_of = BTreeMap::new();
    let mut vertices = Vec::with_capacity(n);
    for (i, key) in keys.iter().enumerate() {
        let p = pose[i]
            .or_else(|| robot_from_submap.get(key).copied())
            .unwrap_or(Pose2::IDENTITY);
        let v = graph.add_vertex(p, anchor[i] == i);
        vertex_of.insert(*key, v);
        vertices.push(v);
    }
    for (i, j, c) in intra_used {
        graph.add_constraint(Constraint {
            from: vertices[i],
            to: vertices[j],
            from_from_to: c.from_from_to,
            information: c.information,
            kernel: RobustKernel::None,
            kind: ConstraintKind::Consecutive,
            active: true,
        })?;
    }
    let mut inter_constraints = Vec::with_capacity(inter_used.len());
    for (i, j, c) in inter_used {
        let constraint = Constraint {
            from: vertices[i],
            to: vertices[j],
            from_from_to: c.a_from_b,
            information: inter_information,
            kernel: inter_kernel,
            kind: ConstraintKind::LoopClosure,
            active: true,
        };
        graph.add_constraint(constraint)?;
        inter_constraints.push((c.id, constraint));
    }
    let anchor_of = keys
        .iter()
        .enumerate()
        .map(|(i, k)| (*k, keys[anchor[i]]))
        .collect();
    Ok(Built {
        graph,
        vertex_of,
        anchor_of,
        inter_constraints,
    })
}
