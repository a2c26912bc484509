//! Multi-robot merge bench: one full re-solve of the merge (pairwise consistency per robot
//! pair, components, initial estimates, the global pose graph, the version digest) against
//! the number of sub-maps (10, 100, 1000), three robots with drifting chains and one
//! inter-robot match per 4 sub-maps (a tenth of them false).
//!
//! Run: `cargo bench -p meshslam-slam --bench merge`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use meshslam_slam::Pose2;
use meshslam_slam::merge::{
    InterConstraintId, MapMerger, MergeOptions, MergeSubmap, RobotId, SubmapKey, chain_constraints,
    submap_content_hash,
};
use meshslam_slam::pose_graph::diagonal_information;
use meshslam_slam::submap::{Submap, SubmapIndex};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

const ROBOTS: u32 = 3;

/// A merger with everything added and nothing solved yet.
fn merger(num_submaps: usize, seed: u64) -> MapMerger {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut m = MapMerger::new(MergeOptions::default()).unwrap();
    let per_robot = num_submaps.div_ceil(ROBOTS as usize);
    // Every robot drives the same lawn-mower path (2 m per sub-map, rows of 20), from its
    // own unknown start.
    let truth = |k: usize| {
        let (row, col) = (k / 20, k % 20);
        let x = if row % 2 == 0 { col } else { 19 - col } as f64 * 2.0;
        Pose2::new(
            x,
            row as f64 * 3.0,
            if row % 2 == 0 {
                0.0
            } else {
                std::f64::consts::PI
            },
        )
    };
    let starts = [
        Pose2::IDENTITY,
        Pose2::new(5.0, -3.0, 1.0),
        Pose2::new(-7.0, 2.0, -2.0),
    ];
    let empty = Arc::new(Submap::new(SubmapIndex(0), Pose2::IDENTITY, 0.05, 64));
    let mut reported: Vec<Vec<Pose2>> = Vec::new();
    for r in 0..ROBOTS {
        let start_inv = starts[r as usize].inverse();
        let mut poses = Vec::with_capacity(per_robot);
        let mut est = start_inv * truth(0);
        for k in 0..per_robot {
            if k > 0 {
                let z = truth(k - 1).between(&truth(k));
                est = est
                    * Pose2::new(
                        z.x_m * 1.005,
                        z.y_m,
                        z.theta_rad + rng.random_range(-0.003..0.003),
                    );
            }
            poses.push(est);
            let key = SubmapKey::new(r, k as u32);
            m.add_submap(MergeSubmap {
                key,
                robot_from_submap: est,
                submap: Arc::clone(&empty),
                content_hash: submap_content_hash(
                    &est,
                    &Submap::new(SubmapIndex(k as u32), est, 0.05, 64),
                ),
            })
            .unwrap();
        }
        let indexed: Vec<(SubmapIndex, Pose2)> = poses
            .iter()
            .enumerate()
            .map(|(k, p)| (SubmapIndex(k as u32), *p))
            .collect();
        for c in chain_constraints(RobotId(r), &indexed, diagonal_information(1e3, 1e4)) {
            m.add_intra_constraint(c).unwrap();
        }
        reported.push(poses);
    }
    // Inter-robot matches: same place seen by two robots (true relative pose + noise), a
    // tenth of them false.
    let num_matches = (num_submaps / 4).max(2);
    for i in 0..num_matches {
        let (ra, rb) = [(0u32, 1u32), (1, 2), (0, 2)][i % 3];
        let k = rng.random_range(0..per_robot);
        let t = starts[ra as usize].inverse() * truth(k);
        let u = starts[rb as usize].inverse() * truth(k);
        let mut a_from_b = t.between(&u);
        a_from_b = a_from_b
            * Pose2::new(
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.01..0.01),
            );
        if i % 10 == 9 {
            a_from_b = a_from_b * Pose2::new(2.0, -1.0, 0.7);
        }
        let id = InterConstraintId {
            a: SubmapKey::new(ra, k as u32),
            b: SubmapKey::new(rb, k as u32),
        };
        m.add_inter_match(id, a_from_b, 0.7).unwrap();
    }
    m
}

fn bench_merge_solve(c: &mut Criterion) {
    let mut group = c.benchmark_group("merge_solve");
    group.sample_size(10);
    for n in [10usize, 100, 1000] {
        let base = merger(n, 7);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched(
                || base.clone(),
                |mut m| {
                    m.update(0).unwrap();
                    m
                },
                BatchSize::LargeInput,
            );
        });
    }
    group.finish();
}

criterion_group!(benches, bench_merge_solve);
criterion_main!(benches);
