//! Landmark FastSLAM on a synthetic world: known landmarks, a robot driving loops with
//! noisy, biased velocity odometry and a noisy range-bearing sensor with a limited field of
//! view. The filter must end far closer to the truth than dead reckoning, and be
//! deterministic for a seed.

use meshslam_slam::Pose2;
use meshslam_slam::landmark::{
    FastSlam, FusionRule, LandmarkSlamOptions, PathPoint, Proposal, RangeBearing, RemoteLandmarks,
    VelocityInput,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

struct World {
    landmarks: Vec<(u32, f64, f64)>,
    /// (stamp_ns, true pose) at every odometry tick.
    truth: Vec<(u64, Pose2)>,
    odometry: Vec<VelocityInput>,
    /// (stamp_ns, observations)
    frames: Vec<(u64, Vec<RangeBearing>)>,
}

const DT_NS: u64 = 20_000_000;

fn world(seed: u64, duration_s: f64) -> World {
    world_from(seed, duration_s, 0.0)
}

/// The same landmarks and circle, the robot starting `start_angle_rad` round it.
fn world_from(seed: u64, duration_s: f64, start_angle_rad: f64) -> World {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let unit = Normal::new(0.0, 1.0).unwrap();
    // Landmarks on a ring around the driven circle plus a few inside.
    let mut landmarks = Vec::new();
    for k in 0..12 {
        let a = k as f64 * std::f64::consts::TAU / 12.0;
        landmarks.push((100 + k, 4.5 * a.cos(), 4.5 * a.sin()));
    }
    landmarks.extend([(200, 1.5, 0.5), (201, -1.0, -1.5), (202, 0.2, 2.0)]);
    let a = start_angle_rad;
    let mut pose = Pose2::new(
        3.0 * a.cos(),
        3.0 * a.sin(),
        a + std::f64::consts::FRAC_PI_2,
    );
    let (mut truth, mut odometry, mut frames) = (Vec::new(), Vec::new(), Vec::new());
    let steps = (duration_s * 1e9 / DT_NS as f64) as u64;
    let dt = DT_NS as f64 * 1e-9;
    for k in 0..=steps {
        let stamp_ns = 1_000_000_000_000 + k * DT_NS;
        let t = k as f64 * dt;
        // A circle of radius 3 m with speed changes and a small weave.
        let v = 0.3 + 0.1 * (0.05 * t).sin();
        let w = v / 3.0 + 0.05 * (0.5 * t).sin();
        truth.push((stamp_ns, pose));
        // Odometry: 3 % scale error on v, 0.01 rad/s bias and white noise on ω.
        odometry.push(VelocityInput {
            stamp_ns,
            v_mps: v * 1.03 + 0.02 * unit.sample(&mut rng),
            omega_radps: w + 0.01 + 0.05 * unit.sample(&mut rng),
        });
        if k % 10 == 0 {
            let mut obs = Vec::new();
            for &(id, x, y) in &landmarks {
                let (dx, dy) = (x - pose.x_m, y - pose.y_m);
                let range = dx.hypot(dy);
                let bearing = meshslam_slam::normalize_angle(dy.atan2(dx) - pose.theta_rad);
                if range < 6.0 && bearing.abs() < 1.2 {
                    obs.push(RangeBearing {
                        landmark_id: id,
                        range_m: range + 0.05 * unit.sample(&mut rng),
                        bearing_rad: bearing + 0.02 * unit.sample(&mut rng),
                    });
                }
            }
            if !obs.is_empty() {
                frames.push((stamp_ns, obs));
            }
        }
        pose = pose * Pose2::new(v * dt, 0.0, w * dt);
    }
    World {
        landmarks,
        truth,
        odometry,
        frames,
    }
}

fn run(world: &World, options: LandmarkSlamOptions, seed: u64) -> FastSlam {
    let (t0, start) = world.truth[0];
    let mut slam = FastSlam::new(options, seed, t0, start).unwrap();
    let mut frames = world.frames.iter().peekable();
    for odo in &world.odometry {
        while let Some((stamp, obs)) = frames.peek() {
            if *stamp > odo.stamp_ns {
                break;
            }
            slam.add_observations(*stamp, obs).unwrap();
            frames.next();
        }
        slam.add_velocity(odo).unwrap();
    }
    slam
}

fn truth_at(world: &World, stamp_ns: u64) -> Pose2 {
    let i = world.truth.partition_point(|(s, _)| *s < stamp_ns);
    world.truth[i.min(world.truth.len() - 1)].1
}

fn rmse(world: &World, path: &[PathPoint], pose_of: impl Fn(&PathPoint) -> Pose2) -> f64 {
    let sum: f64 = path
        .iter()
        .map(|p| {
            let (e, t) = (pose_of(p), truth_at(world, p.stamp_ns));
            (e.x_m - t.x_m).powi(2) + (e.y_m - t.y_m).powi(2)
        })
        .sum();
    (sum / path.len() as f64).sqrt()
}

fn check_convergence(proposal: Proposal) {
    let world = world(11, 240.0);
    let options = LandmarkSlamOptions {
        proposal,
        ..LandmarkSlamOptions::default()
    };
    let slam = run(&world, options, 5);
    let path = slam.best_path();
    let start = world.truth[0].1;
    let filter = rmse(&world, &path, |p| p.map_from_robot);
    let online = rmse(&world, slam.online_trajectory(), |p| p.map_from_robot);
    let odometry = rmse(&world, &path, |p| start * p.odom_from_robot);
    println!(
        "{proposal:?}: {} path points, {} frames, ATE filter {filter:.3} m, online {online:.3} m, odometry {odometry:.3} m",
        path.len(),
        world.frames.len()
    );
    assert!(
        path.len() > world.frames.len(),
        "one path point per frame at least"
    );
    assert!(
        odometry > 1.0,
        "the scenario must make dead reckoning drift: {odometry}"
    );
    // Observed with these seeds: FastSLAM 2.0 0.15 m, 1.0 0.08 m (the map floats by about
    // the error of the first landmark initialisations; dead reckoning drifts 3.5 m).
    assert!(filter < 0.3, "filter ATE {filter} m");
    assert!(online < 0.3, "online ATE {online} m");
    assert!(filter < odometry / 8.0);
    let map = slam.landmarks();
    assert_eq!(map.len(), world.landmarks.len());
    for entry in &map {
        let &(_, x, y) = world
            .landmarks
            .iter()
            .find(|l| l.0 == entry.landmark_id)
            .unwrap();
        let err = (entry.estimate.mean_m.x - x).hypot(entry.estimate.mean_m.y - y);
        assert!(err < 0.4, "landmark {} off by {err} m", entry.landmark_id);
    }
    assert!(slam.stats().resamples > 0);
}

#[test]
fn fastslam2_converges_far_below_dead_reckoning() {
    check_convergence(Proposal::FastSlam2);
}

#[test]
fn fastslam1_converges_far_below_dead_reckoning() {
    check_convergence(Proposal::FastSlam1);
}

fn path_bytes(slam: &FastSlam) -> Vec<u8> {
    let mut bytes = Vec::new();
    for p in slam.best_path() {
        bytes.extend(p.stamp_ns.to_le_bytes());
        for v in [
            p.map_from_robot.x_m,
            p.map_from_robot.y_m,
            p.map_from_robot.theta_rad,
        ] {
            bytes.extend(v.to_le_bytes());
        }
    }
    for l in slam.landmarks() {
        bytes.extend(l.estimate.mean_m.x.to_le_bytes());
        bytes.extend(l.estimate.mean_m.y.to_le_bytes());
    }
    bytes
}

#[test]
fn same_seed_gives_identical_bytes() {
    let world = world(3, 60.0);
    let a = path_bytes(&run(&world, LandmarkSlamOptions::default(), 42));
    let b = path_bytes(&run(&world, LandmarkSlamOptions::default(), 42));
    let c = path_bytes(&run(&world, LandmarkSlamOptions::default(), 43));
    assert!(!a.is_empty());
    assert_eq!(a, b, "same seed, different result");
    assert_ne!(a, c, "the seed has no effect");
}

#[test]
fn rejects_time_going_backwards_and_bad_input() {
    let mut slam =
        FastSlam::new(LandmarkSlamOptions::default(), 1, 1_000, Pose2::IDENTITY).unwrap();
    slam.add_velocity(&VelocityInput {
        stamp_ns: 2_000,
        v_mps: 0.1,
        omega_radps: 0.0,
    })
    .unwrap();
    let err = slam.add_velocity(&VelocityInput {
        stamp_ns: 1_500,
        v_mps: 0.1,
        omega_radps: 0.0,
    });
    assert!(err.unwrap_err().to_string().contains("older"));
    let err = slam.add_velocity(&VelocityInput {
        stamp_ns: 3_000,
        v_mps: f64::NAN,
        omega_radps: 0.0,
    });
    assert!(err.unwrap_err().to_string().contains("non-finite"));
    let bad = [
        RangeBearing {
            landmark_id: 1,
            range_m: f64::NAN,
            bearing_rad: 0.0,
        },
        RangeBearing {
            landmark_id: 1,
            range_m: 0.0,
            bearing_rad: 0.0,
        },
    ];
    let report = slam.add_observations(3_000, &bad).unwrap();
    assert_eq!(
        (report.observations_used, report.observations_invalid),
        (0, 2)
    );
    assert!(slam.landmarks().is_empty());
    let options = LandmarkSlamOptions {
        num_particles: 0,
        ..LandmarkSlamOptions::default()
    };
    assert!(FastSlam::new(options, 1, 0, Pose2::IDENTITY).is_err());
}

/// Two robots on the same site, each publishing its own landmark map every second and
/// fusing the other's (what `meshslam-sim landmark --mode together` does over the wire).
fn run_pair(worlds: [&World; 2], seed: u64, rule: Option<FusionRule>) -> [FastSlam; 2] {
    let options = LandmarkSlamOptions::default();
    let new = |w: &World| {
        let (t0, start) = w.truth[0];
        FastSlam::new(options.clone(), seed, t0, start).unwrap()
    };
    let mut slams = [new(worlds[0]), new(worlds[1])];
    let mut remote = [RemoteLandmarks::new(), RemoteLandmarks::new()];
    let mut frames = [
        worlds[0].frames.iter().peekable(),
        worlds[1].frames.iter().peekable(),
    ];
    let gate = options.gate_mahalanobis_sq;
    // Both worlds tick at the same stamps.
    for (k, (o0, o1)) in worlds[0]
        .odometry
        .iter()
        .zip(&worlds[1].odometry)
        .enumerate()
    {
        for (r, odo) in [o0, o1].into_iter().enumerate() {
            while let Some((stamp, obs)) = frames[r].peek() {
                if *stamp > odo.stamp_ns {
                    break;
                }
                slams[r].add_observations(*stamp, obs).unwrap();
                frames[r].next();
            }
            slams[r].add_velocity(odo).unwrap();
        }
        let Some(rule) = rule else { continue };
        if k % 50 == 49 {
            for r in 0..2 {
                let own = slams[r]
                    .landmarks()
                    .into_iter()
                    .map(|l| (l.landmark_id, l.estimate));
                remote[1 - r].receive(r as u32, o0.stamp_ns, own);
            }
            for r in 0..2 {
                let combined = remote[r].combined(rule, gate);
                slams[r].set_external_landmarks(&combined, rule);
            }
        }
    }
    slams
}

fn landmark_rmse(world: &World, slam: &FastSlam) -> f64 {
    let map = slam.fused_landmarks();
    let sum: f64 = map
        .iter()
        .map(|e| {
            let &(_, x, y) = world
                .landmarks
                .iter()
                .find(|l| l.0 == e.landmark_id)
                .unwrap();
            (e.estimate.mean_m.x - x).powi(2) + (e.estimate.mean_m.y - y).powi(2)
        })
        .sum();
    (sum / map.len() as f64).sqrt()
}

#[test]
fn two_robots_sharing_landmarks_beat_each_alone() {
    for rule in [FusionRule::Independent, FusionRule::CovarianceIntersection] {
        let (mut alone_ate, mut together_ate) = (0.0, 0.0);
        let (mut alone_lm, mut together_lm) = (0.0, 0.0);
        for seed in 0..3u64 {
            // Robot B starts half-way round the circle: early on it sees what A has not.
            let a = world_from(20 + seed, 90.0, 0.0);
            let b = world_from(40 + seed, 90.0, std::f64::consts::PI);
            let alone = run_pair([&a, &b], seed, None);
            let together = run_pair([&a, &b], seed, Some(rule));
            for (w, (al, to)) in [&a, &b].into_iter().zip(alone.iter().zip(&together)) {
                alone_ate += rmse(w, &al.best_path(), |p| p.map_from_robot);
                together_ate += rmse(w, &to.best_path(), |p| p.map_from_robot);
                alone_lm += landmark_rmse(w, al);
                together_lm += landmark_rmse(w, to);
                assert_eq!(to.fused_landmarks().len(), w.landmarks.len());
                // What a robot publishes stays its own.
                assert!(to.landmarks().iter().all(|l| l.estimate.num_observations
                    <= to.stats().observations_used as u32));
            }
        }
        println!(
            "{rule:?}: sum of 6 ATE alone {alone_ate:.3} m, together {together_ate:.3} m; landmark RMSE alone {alone_lm:.3} m, together {together_lm:.3} m"
        );
        assert!(
            together_ate < alone_ate,
            "{rule:?}: {together_ate} vs {alone_ate}"
        );
        assert!(
            together_lm < alone_lm,
            "{rule:?}: {together_lm} vs {alone_lm}"
        );
    }
}

#[test]
fn sharing_is_deterministic_and_nothing_shared_is_alone() {
    let a = world_from(5, 30.0, 0.0);
    let b = world_from(6, 30.0, 2.0);
    let bytes = |slams: &[FastSlam; 2]| [path_bytes(&slams[0]), path_bytes(&slams[1])];
    let one = bytes(&run_pair([&a, &b], 8, Some(FusionRule::Independent)));
    let two = bytes(&run_pair([&a, &b], 8, Some(FusionRule::Independent)));
    assert_eq!(one, two, "same seed, different bytes");
    let alone = bytes(&run_pair([&a, &b], 8, None));
    assert_ne!(one, alone, "sharing changed nothing");
    // Alone equals each robot run by itself, and an empty external map is no-op.
    assert_eq!(
        alone[0],
        path_bytes(&run(&a, LandmarkSlamOptions::default(), 8))
    );
    let mut slam = run(&a, LandmarkSlamOptions::default(), 8);
    slam.set_external_landmarks(&Default::default(), FusionRule::Independent);
    assert_eq!(slam.fused_landmarks(), slam.landmarks());
}
