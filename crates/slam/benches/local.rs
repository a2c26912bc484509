//! Local SLAM benches: scan insertion, scan matching, and one particle-filter update at 30
//! and 100 particles, on a synthetic 180-beam scan of an office-sized room (like the
//! benchmark logs' SICK scans).
//!
//! Run: `cargo bench -p meshslam-slam --bench local`

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use meshslam_slam::grid::{InsertionModel, OccupancyGrid};
use meshslam_slam::likelihood::ProbabilityView;
use meshslam_slam::local_slam::{LocalSlam, LocalSlamOptions};
use meshslam_slam::matching::{MatchingOptions, match_scan};
use meshslam_slam::scan::{RangeScan, ScanOptions};
use meshslam_slam::{LaserScanInput, OdometryInput, Pose2};
use std::hint::black_box;

type Segment = ((f64, f64), (f64, f64));

fn walls() -> Vec<Segment> {
    // 12 m × 9 m room with inner walls and furniture.
    vec![
        ((-6.01, -4.52), (6.03, -4.52)),
        ((6.03, -4.52), (6.03, 4.48)),
        ((6.03, 4.48), (-6.01, 4.48)),
        ((-6.01, 4.48), (-6.01, -4.52)),
        ((-2.0, -4.52), (-2.0, -1.0)),
        ((2.5, 4.48), (2.5, 1.2)),
        ((0.3, -0.4), (1.1, -0.4)),
        ((1.1, -0.4), (1.1, 0.3)),
        ((-4.0, 2.0), (-3.2, 2.6)),
    ]
}

fn cast(walls: &[Segment], x: f64, y: f64, a: f64) -> f64 {
    let (dx, dy) = (a.cos(), a.sin());
    let mut best = f64::INFINITY;
    for &((x1, y1), (x2, y2)) in walls {
        let (ex, ey) = (x2 - x1, y2 - y1);
        let den = dx * ey - dy * ex;
        if den.abs() < 1e-12 {
            continue;
        }
        let (wx, wy) = (x1 - x, y1 - y);
        let t = (wx * ey - wy * ex) / den;
        let u = (wx * dy - wy * dx) / den;
        if t > 1e-9 && (0.0..=1.0).contains(&u) {
            best = best.min(t);
        }
    }
    best
}

fn laser(pose: &Pose2, stamp_ns: u64) -> LaserScanInput {
    let ranges_m = (0..180)
        .map(|i| {
            let a = pose.theta_rad - std::f64::consts::FRAC_PI_2 + f64::from(i).to_radians();
            let r = cast(&walls(), pose.x_m, pose.y_m, a);
            // Deterministic pseudo-noise of ±1 cm.
            (r + 0.01 * ((f64::from(i) * 12.9898 + stamp_ns as f64 * 1e-8).sin())) as f32
        })
        .collect();
    LaserScanInput {
        stamp_ns,
        angle_min_rad: -std::f64::consts::FRAC_PI_2,
        angle_increment_rad: 1f64.to_radians(),
        range_max_m: 81.0,
        ranges_m,
        robot_from_laser: Pose2::IDENTITY,
    }
}

fn path(i: u32) -> Pose2 {
    let t = f64::from(i) * 0.02;
    Pose2::new(
        -3.0 + 3.0 * t.cos(),
        -1.5 + 1.5 * t.sin(),
        t + std::f64::consts::FRAC_PI_2,
    )
}

fn built_grid(n: u32) -> OccupancyGrid {
    let mut g = OccupancyGrid::new(0.05);
    for i in 0..n {
        let p = path(i);
        g.insert_scan(
            &p,
            &RangeScan::from_input(&laser(&p, u64::from(i)), &ScanOptions::default()),
            &InsertionModel::default(),
        );
    }
    g
}

fn bench_insertion(c: &mut Criterion) {
    let p = path(0);
    let scan = RangeScan::from_input(&laser(&p, 0), &ScanOptions::default());
    let mut g = built_grid(20);
    c.bench_function("insert_scan_180_beams_5cm", |b| {
        b.iter(|| g.insert_scan(black_box(&p), black_box(&scan), &InsertionModel::default()));
    });
    let base = built_grid(20);
    c.bench_function("insert_scan_into_shared_copy", |b| {
        b.iter(|| {
            let mut copy = base.clone();
            copy.insert_scan(black_box(&p), black_box(&scan), &InsertionModel::default());
            copy
        });
    });
}

fn bench_matching(c: &mut Criterion) {
    let g = built_grid(45);
    let view = ProbabilityView::new(&g, 0.1);
    let truth = path(50);
    let scan = RangeScan::from_input(&laser(&truth, 50), &ScanOptions::default());
    let options = MatchingOptions::default();
    let points = scan.thinned_hits(options.voxel_size_m);
    let predicted = truth * Pose2::new(0.04, -0.03, 0.02);
    c.bench_function("match_scan_correlative_and_refine", |b| {
        b.iter(|| match_scan(&view, black_box(&predicted), black_box(&points), &options));
    });
    let mut refine_only = options.clone();
    refine_only.correlative.linear_window_m = 0.0;
    refine_only.correlative.angular_window_rad = 0.0;
    c.bench_function("match_scan_refine_only", |b| {
        b.iter(|| {
            match_scan(
                &view,
                black_box(&predicted),
                black_box(&points),
                &refine_only,
            )
        });
    });
}

fn bench_filter(c: &mut Criterion) {
    let mut group = c.benchmark_group("filter_update");
    group.sample_size(20);
    for particles in [30u32, 100] {
        let mut options = LocalSlamOptions::default();
        options.particles.num_particles = particles;
        options.motion_filter.max_distance_m = 0.0;
        options.motion_filter.max_angle_rad = 0.0;
        let mut slam = LocalSlam::new(options, 7);
        let mut i = 0u32;
        // Warm up: a sub-map with content.
        for _ in 0..30 {
            let p = path(i);
            slam.add_odometry(&OdometryInput {
                stamp_ns: u64::from(i) * 100_000_000,
                odom_from_robot: p,
            });
            slam.add_scan(&laser(&p, u64::from(i) * 100_000_000));
            i += 1;
        }
        group.bench_with_input(
            BenchmarkId::from_parameter(particles),
            &particles,
            |b, _| {
                b.iter(|| {
                    let p = path(i);
                    let stamp_ns = u64::from(i) * 100_000_000;
                    slam.add_odometry(&OdometryInput {
                        stamp_ns,
                        odom_from_robot: p,
                    });
                    let out = slam.add_scan(&laser(&p, stamp_ns));
                    i += 1;
                    out
                });
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench_insertion, bench_matching, bench_filter);
criterion_main!(benches);
