//! Exploration benches on a 400 × 400 grid (20 m × 20 m at 5 cm): an office of 4 × 4 rooms
//! with doors, of which the left half is mapped (so there are frontiers along the middle)
//! or, for the path searches, all of it.
//!
//! Run: `cargo bench -p meshslam-slam --bench explore`

// A bench binary: set-up failures may panic.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use criterion::{Criterion, criterion_group, criterion_main};
use meshslam_slam::Pose2;
use meshslam_slam::explore::{
    ClassifyOptions, Costmap, CostmapOptions, FrontierOptions, NavGrid, PlanOptions, RobotMode,
    RobotState, astar, detect_frontiers, distance_field, plan_goals,
};
use meshslam_slam::grid::{CellIndex, OccupancyGrid};
use std::hint::black_box;

const SIDE: i32 = 400;
const RES_M: f64 = 0.05;

/// True for wall cells: outer walls, room walls every 100 cells with 20-cell doors.
fn wall(x: i32, y: i32) -> bool {
    let on_grid = |v: i32| v % 100 < 3;
    let door = |v: i32| (v % 100) > 40 && (v % 100) < 60;
    (on_grid(x) && !door(y)) || (on_grid(y) && !door(x)) || x >= SIDE - 3 || y >= SIDE - 3
}

fn occupancy(known_width: i32) -> OccupancyGrid {
    let mut g = OccupancyGrid::new(RES_M);
    for y in 0..SIDE {
        for x in 0..known_width {
            let l = if wall(x, y) { 2.0 } else { -2.0 };
            g.update_log_odds(CellIndex::new(x, y), l, -2.0, 2.0);
        }
    }
    g
}

fn costmap(known_width: i32) -> Costmap {
    let nav = NavGrid::from_occupancy(&occupancy(known_width), &ClassifyOptions::default())
        .expect("classify");
    Costmap::new(nav, &CostmapOptions::default()).expect("costmap")
}

fn benches(c: &mut Criterion) {
    let half = occupancy(SIDE / 2);
    c.bench_function("explore/classify_400x400", |b| {
        b.iter(|| NavGrid::from_occupancy(black_box(&half), &ClassifyOptions::default()))
    });
    let nav = NavGrid::from_occupancy(&half, &ClassifyOptions::default()).expect("classify");
    c.bench_function("explore/costmap_400x400", |b| {
        b.iter(|| Costmap::new(black_box(nav.clone()), &CostmapOptions::default()))
    });
    let half_cm = costmap(SIDE / 2);
    let fopts = FrontierOptions::default();
    let frontiers = detect_frontiers(&half_cm, &fopts).expect("frontiers");
    println!("frontiers on the half-mapped grid: {}", frontiers.len());
    c.bench_function("explore/frontiers_400x400", |b| {
        b.iter(|| detect_frontiers(black_box(&half_cm), &fopts))
    });

    let full = costmap(SIDE);
    let (start, goal) = (CellIndex::new(50, 50), CellIndex::new(350, 350));
    let path = astar(&full, start, goal, usize::MAX).expect("path");
    println!(
        "A* corner to corner: {:.1} m, {} cells expanded",
        path.length_m, path.expanded
    );
    c.bench_function("explore/astar_400x400_corner_to_corner", |b| {
        b.iter(|| astar(black_box(&full), start, goal, usize::MAX))
    });
    c.bench_function("explore/distance_field_400x400", |b| {
        b.iter(|| distance_field(black_box(&full), start, usize::MAX))
    });
    let robots: Vec<RobotState> = [(2.5, 2.5), (7.5, 2.5), (2.5, 7.5)]
        .iter()
        .map(|&(x, y)| RobotState {
            map_from_robot: Pose2::new(x, y, 0.0),
            mode: RobotMode::Explore,
            home_m: (2.5, 2.5),
            previous_goal_m: None,
        })
        .collect();
    let popts = PlanOptions::default();
    c.bench_function("explore/plan_goals_3_robots_400x400", |b| {
        b.iter(|| plan_goals(black_box(&half_cm), &frontiers, &robots, &popts))
    });
}

criterion_group! {
    name = explore;
    config = Criterion::default().sample_size(20);
    targets = benches
}
criterion_main!(explore);
