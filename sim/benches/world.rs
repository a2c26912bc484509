//! Ray casting and sensor generation speed in the shipped worlds' generator output.
//!
//! cargo bench -p meshslam-sim --bench world

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use meshslam_sim::robot::Scene;
use meshslam_sim::sensors::{LaserParams, SonarParams, laser_scan, sonar_ring};
use meshslam_sim::world::generate::{WorldKind, generate};
use meshslam_slam::Pose2;
use rand::SeedableRng;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for kind in [WorldKind::Office, WorldKind::Collapsed] {
        let site = generate(kind, 2, "bench").unwrap();
        let home = site.marks.home;
        // Poses spread over the reachable floor: the objects of interest.
        let poses: Vec<Pose2> = site
            .marks
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| Pose2::new(o.x_m, o.y_m, i as f64))
            .chain([home])
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let laser = LaserParams::default();
        let name = format!("{kind:?}").to_lowercase();
        c.bench_function(&format!("{name}/laser_scan_181x30m"), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % poses.len();
                black_box(laser_scan(
                    &Scene::world_only(&site.world),
                    &poses[i],
                    &laser,
                    0,
                    &mut rng,
                ))
            });
        });
        let sonar = SonarParams::default();
        c.bench_function(&format!("{name}/sonar_ring_16x5"), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % poses.len();
                black_box(sonar_ring(
                    &Scene::world_only(&site.world),
                    &poses[i],
                    &sonar,
                    0,
                    &mut rng,
                ))
            });
        });
        c.bench_function(&format!("{name}/walls_crossed_home_to_objects"), |b| {
            b.iter(|| {
                let mut n = 0;
                for p in &poses {
                    n += site
                        .world
                        .walls_crossed([home.x_m, home.y_m], [p.x_m, p.y_m]);
                }
                black_box(n)
            });
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
