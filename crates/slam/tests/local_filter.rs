//! The particle filter tracks a robot through a synthetic corridor with drifting odometry;
//! same seed -> identical trajectories; every scan yields exactly one node, in order.

use crate::local_world::{DriftingOdometry, Laser, corridor, corridor_path};
use meshslam_slam::Pose2;
use meshslam_slam::local_slam::{LocalSlam, LocalSlamOptions, TrajectoryNode};

/// Runs local SLAM over the corridor; returns the committed nodes, ground truth per node
/// and the odometry pose per node.
pub fn run_corridor(
    options: &LocalSlamOptions,
    seed: u64,
    num_scans: usize,
) -> (Vec<TrajectoryNode>, Vec<Pose2>, Vec<Pose2>) {
    let walls = corridor();
    let path = corridor_path(num_scans);
    let mut laser = Laser::new(seed ^ 0xABCD, 0.01);
    let mut odom = DriftingOdometry::new(1.03, 0.01);
    let mut slam = LocalSlam::new(options.clone(), seed);
    let mut nodes = Vec::new();
    let mut odom_poses = Vec::new();
    for (i, truth) in path.iter().enumerate() {
        let stamp_ns = i as u64 * 100_000_000;
        let o = odom.update(truth, stamp_ns);
        odom_poses.push(o.odom_from_robot);
        slam.add_odometry(&o);
        let out = slam.add_scan(&laser.scan(&walls, truth, stamp_ns));
        nodes.extend(out.committed_nodes);
    }
    nodes.extend(slam.finish().committed_nodes);
    (nodes, path, odom_poses)
}

#[test]
fn filter_tracks_a_robot_through_a_corridor() {
    let options = LocalSlamOptions::default();
    let (nodes, truth, odom) = run_corridor(&options, 7, 560);
    assert_eq!(nodes.len(), truth.len(), "one node per scan");
    for (i, n) in nodes.iter().enumerate() {
        assert_eq!(n.index as usize, i, "nodes committed in order");
    }
    // The local frame is the first robot pose.
    let mut max_err: f64 = 0.0;
    let mut max_heading_err: f64 = 0.0;
    for (n, t) in nodes.iter().zip(&truth) {
        let e = truth[0].between(t).between(&n.local_from_robot);
        max_err = max_err.max(e.translation_norm_m());
        max_heading_err = max_heading_err.max(e.theta_rad.abs());
    }
    let last = truth.len() - 1;
    let odom_err = truth[0]
        .between(&truth[last])
        .between(&odom[0].between(&odom[last]))
        .translation_norm_m();
    eprintln!(
        "corridor: max SLAM error {max_err:.3} m, {:.2}°; odometry final error {odom_err:.3} m",
        max_heading_err.to_degrees()
    );
    assert!(
        odom_err > 0.5,
        "the test must have odometry drift to correct ({odom_err})"
    );
    assert!(max_err < 0.15, "max translation error {max_err}");
    assert!(
        max_heading_err < 0.03,
        "max heading error {max_heading_err}"
    );
    assert!(nodes.iter().any(|n| !n.inserted) || options.motion_filter.max_distance_m < 0.05);
}

#[test]
fn same_seed_gives_identical_trajectory_bytes() {
    let options = LocalSlamOptions::default();
    let bytes = |nodes: &[TrajectoryNode]| -> Vec<u64> {
        nodes
            .iter()
            .flat_map(|n| {
                [
                    n.local_from_robot.x_m.to_bits(),
                    n.local_from_robot.y_m.to_bits(),
                    n.local_from_robot.theta_rad.to_bits(),
                ]
            })
            .collect()
    };
    let (a, _, _) = run_corridor(&options, 42, 200);
    let (b, _, _) = run_corridor(&options, 42, 200);
    assert_eq!(bytes(&a), bytes(&b));
    // Run the second on a single-thread pool: parallelism must not change the result.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (c, _, _) = pool.install(|| run_corridor(&options, 42, 200));
    assert_eq!(bytes(&a), bytes(&c));
    let (d, _, _) = run_corridor(&options, 43, 200);
    assert_ne!(bytes(&a), bytes(&d), "a different seed samples differently");
}

/// A burst of late messages stamped on arrival (the intel bag's glitch): at one scan, a
/// stale odometry sample and the scan taken there arrive 10 ms after the current ones.
/// The implausibly fast step is passed through (counted), every scan is still one node,
/// and the filter stays on track.
#[test]
fn a_burst_of_stale_stamps_is_passed_through() {
    let mut options = LocalSlamOptions::default();
    options.motion_filter.max_angular_rate_rad_s = 6.0;
    options.motion_filter.max_speed_m_s = 3.0;
    let walls = corridor();
    let path = corridor_path(400);
    let mut laser = Laser::new(11, 0.01);
    let mut odom = DriftingOdometry::new(1.03, 0.01);
    let mut slam = LocalSlam::new(options, 3);
    let mut nodes = Vec::new();
    let mut truth = Vec::new();
    let mut stale = None;
    for (i, pose) in path.iter().enumerate() {
        let stamp_ns = i as u64 * 100_000_000;
        let o = odom.update(pose, stamp_ns);
        if i == 150 {
            stale = Some((o, *pose));
        }
        slam.add_odometry(&o);
        nodes.extend(
            slam.add_scan(&laser.scan(&walls, pose, stamp_ns))
                .committed_nodes,
        );
        truth.push(*pose);
        if i == 250 {
            let (mut o_stale, pose_stale) = stale.unwrap();
            o_stale.stamp_ns = stamp_ns + 10_000_000;
            slam.add_odometry(&o_stale);
            let scan = laser.scan(&walls, &pose_stale, stamp_ns + 10_000_000);
            nodes.extend(slam.add_scan(&scan).committed_nodes);
            truth.push(pose_stale);
        }
    }
    nodes.extend(slam.finish().committed_nodes);
    assert_eq!(nodes.len(), truth.len(), "one node per scan");
    assert_eq!(slam.stats().implausible_steps, 1, "{:?}", slam.stats());
    let mut max_err: f64 = 0.0;
    for (i, (n, t)) in nodes.iter().zip(&truth).enumerate() {
        if i == 251 {
            continue; // the stale scan itself: placed by its (stale) odometry step
        }
        let e = truth[0].between(t).between(&n.local_from_robot);
        max_err = max_err.max(e.translation_norm_m());
    }
    assert!(max_err < 0.5, "max error {max_err:.3} m");
}
