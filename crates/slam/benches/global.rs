//! Global SLAM benches: pose-graph optimisation time against the number of sub-maps
//! (10, 100, 1000; the multi-robot merge of issue 4 needs these), and branch-and-bound
//! match time (local window and whole sub-map).
//!
//! Run: `cargo bench -p meshslam-slam --bench global`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use meshslam_slam::Pose2;
use meshslam_slam::grid::{InsertionModel, OccupancyGrid};
use meshslam_slam::matching::branch_and_bound::{PrecomputedGrids, SearchWindow};
use meshslam_slam::pose_graph::{
    Constraint, ConstraintKind, PoseGraph, RobustKernel, SolverOptions, VertexId,
    diagonal_information,
};
use meshslam_slam::scan::RangeScan;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// Nodes per sub-map (90 scans per sub-map, a third pass the motion filter).
const NODES_PER_SUBMAP: usize = 30;

/// A drifting trajectory on a lawn-mower path with `num_submaps` sub-maps; every node is in
/// its sub-map and the next (half overlap), consecutive constraints, and a loop closure
/// from every 3rd node to a sub-map of the previous row nearby.
fn synthetic_graph(num_submaps: usize, seed: u64) -> PoseGraph {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let num_nodes = num_submaps * NODES_PER_SUBMAP;
    let row = 200; // nodes per row
    let truth: Vec<Pose2> = (0..num_nodes)
        .map(|i| {
            let (r, k) = (i / row, i % row);
            let x = if r % 2 == 0 {
                k as f64 * 0.2
            } else {
                (row - 1 - k) as f64 * 0.2
            };
            let heading = if r % 2 == 0 {
                0.0
            } else {
                std::f64::consts::PI
            };
            Pose2::new(x, r as f64 * 1.5, heading)
        })
        .collect();
    let mut graph = PoseGraph::new();
    let mut estimate = truth[0];
    let mut nodes = Vec::with_capacity(num_nodes);
    for (i, t) in truth.iter().enumerate() {
        if i > 0 {
            let z = truth[i - 1].between(t);
            estimate = estimate
                * Pose2::new(
                    z.x_m * 1.01,
                    z.y_m,
                    z.theta_rad + rng.random_range(-0.003..0.003),
                );
        }
        nodes.push(graph.add_vertex(estimate, i == 0));
    }
    let submap_anchor = |s: usize| (s * NODES_PER_SUBMAP).min(num_nodes - 1);
    let submaps: Vec<VertexId> = (0..num_submaps)
        .map(|s| graph.add_vertex(graph.pose(nodes[submap_anchor(s)]).unwrap(), false))
        .collect();
    let c = |from, to, z, info, kind, kernel| Constraint {
        from,
        to,
        from_from_to: z,
        information: info,
        kernel,
        kind,
        active: true,
    };
    let local = diagonal_information(1e4, 1e5);
    for i in 1..num_nodes {
        let z = truth[i - 1].between(&truth[i]);
        graph
            .add_constraint(c(
                nodes[i - 1],
                nodes[i],
                z,
                local,
                ConstraintKind::Consecutive,
                RobustKernel::None,
            ))
            .unwrap();
    }
    for i in 0..num_nodes {
        let s = i / NODES_PER_SUBMAP;
        for sm in [s, s.saturating_sub(1)] {
            let z = truth[submap_anchor(sm)].between(&truth[i]);
            graph
                .add_constraint(c(
                    submaps[sm],
                    nodes[i],
                    z,
                    local,
                    ConstraintKind::IntraSubmap,
                    RobustKernel::None,
                ))
                .unwrap();
        }
        if i % 3 == 0 && i >= row {
            // The sub-map holding the node one row back at the same x.
            let r = i / row;
            let back = (r - 1) * row + (row - 1 - i % row);
            let sm = back / NODES_PER_SUBMAP;
            let z = truth[submap_anchor(sm)].between(&truth[i]);
            graph
                .add_constraint(c(
                    submaps[sm],
                    nodes[i],
                    z,
                    diagonal_information(1e4, 1e5),
                    ConstraintKind::LoopClosure,
                    RobustKernel::Huber { delta: 3.0 },
                ))
                .unwrap();
        }
    }
    graph
}

fn bench_optimize(c: &mut Criterion) {
    let mut group = c.benchmark_group("pose_graph_optimize");
    group.sample_size(10);
    let options = SolverOptions {
        max_iterations: 10,
        ..SolverOptions::default()
    };
    for num_submaps in [10usize, 100, 1000] {
        let graph = synthetic_graph(num_submaps, 1);
        group.bench_with_input(BenchmarkId::new("submaps", num_submaps), &graph, |b, g| {
            b.iter_batched(
                || g.clone(),
                |mut g| black_box(g.optimize(&options).unwrap()),
                BatchSize::LargeInput,
            );
        });
    }
    group.finish();
}

fn room_points(world_from_robot: &Pose2) -> Vec<[f32; 2]> {
    let walls = [
        ((-6.0, -4.0), (7.0, -4.0)),
        ((7.0, -4.0), (7.0, 2.0)),
        ((7.0, 2.0), (3.0, 5.0)),
        ((3.0, 5.0), (-6.0, 5.0)),
        ((-6.0, 5.0), (-6.0, -4.0)),
        ((2.0, 0.0), (2.5, 0.6)),
        ((-3.0, 1.0), (-2.2, 1.0)),
    ];
    let inv = world_from_robot.inverse();
    (0..360)
        .filter_map(|k| {
            let a = world_from_robot.theta_rad + f64::from(k).to_radians();
            let (dx, dy) = (a.cos(), a.sin());
            let (ox, oy) = (world_from_robot.x_m, world_from_robot.y_m);
            let mut best = f64::INFINITY;
            for ((x1, y1), (x2, y2)) in walls {
                let (ex, ey) = (x2 - x1, y2 - y1);
                let den = dx * ey - dy * ex;
                if den.abs() < 1e-12 {
                    continue;
                }
                let t = ((x1 - ox) * ey - (y1 - oy) * ex) / den;
                let u = ((x1 - ox) * dy - (y1 - oy) * dx) / den;
                if t > 0.0 && (0.0..=1.0).contains(&u) {
                    best = best.min(t);
                }
            }
            best.is_finite().then(|| {
                let (x, y) = inv.transform_point(ox + best * dx, oy + best * dy);
                [x as f32, y as f32]
            })
        })
        .collect()
}

fn bench_branch_and_bound(c: &mut Criterion) {
    let mut grid = OccupancyGrid::new(0.05);
    for pose in [
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(-3.0, 2.0, 1.0),
        Pose2::new(4.0, -2.0, 2.0),
    ] {
        let scan = RangeScan {
            stamp_ns: 0,
            robot_from_laser: Pose2::IDENTITY,
            hits_robot_m: room_points(&pose),
            misses_robot_m: vec![],
        };
        for _ in 0..5 {
            grid.insert_scan(&pose, &scan, &InsertionModel::default());
        }
    }
    let mut group = c.benchmark_group("branch_and_bound");
    group.bench_function("precompute_depth6", |b| {
        b.iter(|| black_box(PrecomputedGrids::new(&grid, 6, 0.1)))
    });
    let pre = PrecomputedGrids::new(&grid, 6, 0.1);
    let truth = Pose2::new(0.5, 0.3, 0.4);
    // 180° field of view, 1° steps, like the benchmark lasers.
    let points: Vec<[f32; 2]> = room_points(&truth)
        .into_iter()
        .filter(|p| p[0] > 0.0)
        .collect();
    let initial = Pose2::new(truth.x_m - 1.2, truth.y_m + 0.8, truth.theta_rad - 0.2);
    let window = SearchWindow {
        linear_m: 4.0,
        angular_rad: 0.35,
    };
    group.bench_function("local_window_4m_20deg", |b| {
        b.iter(|| black_box(pre.match_in_window(&initial, &points, &window, 0.55)));
    });
    let pre7 = PrecomputedGrids::new(&grid, 7, 0.1);
    group.sample_size(10);
    group.bench_function("full_submap_depth7", |b| {
        b.iter(|| black_box(pre7.match_full(&points, 0.55)))
    });
    group.finish();
}

criterion_group!(benches, bench_optimize, bench_branch_and_bound);
criterion_main!(benches);
