//! Closed-loop exploration: two robots with an ideal 360° range sensor explore a small
//! office world (four rooms, doors, boxes) using the planner (frontiers, costmap, task
//! split, shortcut paths) and the pure-pursuit controller, on the map they build. The test
//! simulates a disc robot that refuses to move into walls, and checks coverage, collisions
//! and that exploration ends by itself.

use crate::explore_world::{RES_M, collides, sense, world};
use meshslam_slam::Pose2;
use meshslam_slam::explore::follow::integrate_unicycle;
use meshslam_slam::explore::{
    ClassifyOptions, Costmap, CostmapOptions, FollowStatus, FrontierOptions, GoalKind, NavGrid,
    PathFollower, PlanOptions, PurePursuitOptions, RobotMode, RobotState, coverage_index_kq,
    coverage_of_map, detect_frontiers, plan_goals,
};
use meshslam_slam::grid::OccupancyGrid;

const ROBOT_RADIUS_M: f64 = 0.2;
const SENSOR_RANGE_M: f64 = 4.0;

fn office() -> NavGrid {
    world(
        16.0,
        10.0,
        &[
            // Vertical wall with a door at y ∈ (4.0, 5.2).
            (7.9, 0.0, 8.1, 4.0),
            (7.9, 5.2, 8.1, 10.0),
            // Left: horizontal wall with a door at x ∈ (2.0, 3.2).
            (0.0, 5.9, 2.0, 6.1),
            (3.2, 5.9, 8.0, 6.1),
            // Right: horizontal wall with a door at x ∈ (12.0, 13.2).
            (8.0, 3.9, 12.0, 4.1),
            (13.2, 3.9, 16.0, 4.1),
            // Boxes.
            (4.0, 2.0, 5.0, 3.0),
            (11.0, 6.5, 12.0, 7.5),
            (14.0, 1.0, 15.0, 2.0),
        ],
    )
}

struct Robot {
    pose: Pose2,
    follower: Option<PathFollower>,
    previous_goal_m: Option<(f64, f64)>,
    driven_m: f64,
    done: bool,
}

#[test]
fn two_robots_explore_an_office_to_95_percent() {
    let truth = office();
    let mut map = OccupancyGrid::new(RES_M);
    let mut robots: Vec<Robot> = [(1.5, 1.5, 0.0), (2.2, 1.0, 1.57)]
        .iter()
        .map(|&(x, y, t)| Robot {
            pose: Pose2::new(x, y, t),
            follower: None,
            previous_goal_m: None,
            driven_m: 0.0,
            done: false,
        })
        .collect();
    let cost_opts = CostmapOptions {
        // Footprint plus half a cell of discretisation plus tracking margin.
        robot_radius_m: ROBOT_RADIUS_M + 0.1,
        inflation_radius_m: 0.7,
        ..CostmapOptions::default()
    };
    let frontier_opts = FrontierOptions {
        min_cluster_cells: 4,
        sensor_range_m: SENSOR_RANGE_M,
        gain_rays: 0,
    };
    let plan_opts = PlanOptions::default();
    let follow_opts = PurePursuitOptions {
        lookahead_m: 0.4,
        ..PurePursuitOptions::default()
    };
    let dt_s = 0.1;
    let mut blocked_steps = 0usize;
    let mut cycles = 0usize;
    let mut finished_at_s = None;
    for step in 0..12_000usize {
        let t_s = step as f64 * dt_s;
        if step % 5 == 0 {
            for r in &robots {
                sense(&truth, &mut map, &r.pose, SENSOR_RANGE_M, 240);
            }
        }
        let need_plan = step % 20 == 0 || robots.iter().any(|r| !r.done && r.follower.is_none());
        if need_plan {
            cycles += 1;
            let nav = NavGrid::from_occupancy(&map, &ClassifyOptions::default()).unwrap();
            let cm = Costmap::new(nav, &cost_opts).unwrap();
            let frontiers = detect_frontiers(&cm, &frontier_opts).unwrap();
            let states: Vec<RobotState> = robots
                .iter()
                .map(|r| RobotState {
                    map_from_robot: r.pose,
                    mode: RobotMode::Explore,
                    home_m: (1.5, 1.5),
                    previous_goal_m: r.previous_goal_m,
                })
                .collect();
            let goals = plan_goals(&cm, &frontiers, &states, &plan_opts).unwrap();
            for (r, g) in robots.iter_mut().zip(goals) {
                match g.kind {
                    GoalKind::Frontier { .. } => {
                        r.done = false;
                        r.previous_goal_m = g.target.map(|c| cm.nav().cell_center_m(c));
                        match r.follower.as_mut() {
                            Some(f) => f.set_path(g.waypoints_m).unwrap(),
                            None => {
                                r.follower =
                                    Some(PathFollower::new(g.waypoints_m, &follow_opts).unwrap());
                            }
                        }
                    }
                    GoalKind::NoReachableFrontier => {
                        r.done = true;
                        r.follower = None;
                    }
                    other => panic!("unexpected goal {other:?}"),
                }
            }
            if robots.iter().all(|r| r.done) {
                finished_at_s = Some(t_s);
                break;
            }
        }
        for r in &mut robots {
            let Some(f) = r.follower.as_mut() else {
                continue;
            };
            let c = f.command(&r.pose, dt_s);
            if c.status == FollowStatus::Arrived {
                r.follower = None;
                continue;
            }
            let next = integrate_unicycle(&r.pose, c.linear_mps, c.angular_rps, dt_s);
            if collides(&truth, next.x_m, next.y_m, ROBOT_RADIUS_M) {
                blocked_steps += 1;
                r.follower = None;
            } else {
                r.driven_m += (next.x_m - r.pose.x_m).hypot(next.y_m - r.pose.y_m);
                r.pose = next;
            }
        }
    }
    let start = truth.cell_of(1.5, 1.5);
    let cov = coverage_of_map(&truth, &[start], &map, &Pose2::IDENTITY);
    let driven: Vec<f64> = robots.iter().map(|r| r.driven_m).collect();
    let kq = coverage_index_kq(cov.seen_area_m2, &driven).unwrap();
    println!(
        "explore loop: coverage {:.3} ({} / {} cells), finished at {:?} s, {cycles} planning \
         cycles, driven {:?} m, KQ {kq:.2} m²/m, blocked steps {blocked_steps}",
        cov.fraction, cov.seen_cells, cov.reachable_cells, finished_at_s, driven
    );
    assert!(finished_at_s.is_some(), "exploration did not finish");
    assert!(cov.fraction >= 0.95, "coverage {}", cov.fraction);
    assert_eq!(blocked_steps, 0, "the controller drove into a wall");
    // Both robots took part.
    assert!(driven.iter().all(|&d| d > 2.0), "{driven:?}");
}
