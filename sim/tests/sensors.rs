//! Sensor models against analytic cases and their noise statistics.

use meshslam_sim::robot::Scene;
use meshslam_sim::sensors::{
    CameraParams, Gyro, GyroParams, LaserParams, Odometry, OdometryParams, SonarParams,
    camera_detections, laser_scan, sonar_ring,
};
use meshslam_sim::world::{Cell, ObjectKind, ObjectOfInterest, World};
use meshslam_slam::Pose2;
use meshslam_slam::ooi::{LocateNoise, fit_ellipse, locate};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A 10 m x 10 m room at 0.05 m with one-cell walls: inner faces at 0.05 and 9.95 m.
fn room() -> World {
    let mut w = World::new(0.05, 0.0, 0.0, 200, 200, Cell::Wall).unwrap();
    w.fill_cells(1, 1, 199, 199, Cell::Free);
    w
}

/// Distance from `(x, y)` along `angle` to the inside of the box `[lo, hi]²`.
fn box_range(x: f64, y: f64, angle: f64, lo: f64, hi: f64) -> f64 {
    let (s, c) = angle.sin_cos();
    let mut r = f64::INFINITY;
    if c > 1e-12 {
        r = r.min((hi - x) / c);
    } else if c < -1e-12 {
        r = r.min((lo - x) / c);
    }
    if s > 1e-12 {
        r = r.min((hi - y) / s);
    } else if s < -1e-12 {
        r = r.min((lo - y) / s);
    }
    r
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt(),
    )
}

#[test]
fn laser_in_a_box_gives_the_box_ranges() {
    let w = room();
    let robot = Pose2::new(4.0, 6.0, 0.3);
    let p = LaserParams {
        range_noise_std_m: 0.0,
        dropout_probability: 0.0,
        ..LaserParams::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let scan = laser_scan(&Scene::world_only(&w), &robot, &p, 42, &mut rng);
    assert_eq!(scan.stamp_ns, 42);
    assert_eq!(scan.ranges_m.len(), 181);
    assert!((scan.angle_min_rad + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    let laser = robot.compose(&p.robot_from_laser);
    for (i, &r) in scan.ranges_m.iter().enumerate() {
        let a = laser.theta_rad + scan.angle_min_rad + i as f64 * scan.angle_increment_rad;
        let expect = box_range(laser.x_m, laser.y_m, a, 0.05, 9.95);
        assert!(
            (f64::from(r) - expect).abs() < 1e-4,
            "beam {i}: {r} vs {expect}"
        );
    }
    // Nothing within range: exactly range_max (no return).
    let short = LaserParams {
        range_max_m: 2.0,
        ..p
    };
    let scan = laser_scan(
        &Scene::world_only(&w),
        &Pose2::new(5.0, 5.0, 0.0),
        &short,
        0,
        &mut rng,
    );
    assert!(scan.ranges_m.iter().all(|&r| r == 2.0));
}

#[test]
fn laser_noise_and_dropouts_have_the_configured_statistics() {
    let w = room();
    let robot = Pose2::new(5.0, 5.0, 1.0);
    let p = LaserParams {
        range_noise_std_m: 0.05,
        dropout_probability: 0.1,
        ..LaserParams::default()
    };
    let clean = LaserParams {
        range_noise_std_m: 0.0,
        dropout_probability: 0.0,
        ..p
    };
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let truth = laser_scan(&Scene::world_only(&w), &robot, &clean, 0, &mut rng).ranges_m;
    let (mut errors, mut dropouts, mut total) = (Vec::new(), 0usize, 0usize);
    for k in 0..60 {
        let scan = laser_scan(&Scene::world_only(&w), &robot, &p, k, &mut rng);
        for (r, t) in scan.ranges_m.iter().zip(&truth) {
            total += 1;
            if r.is_nan() {
                dropouts += 1;
            } else {
                errors.push(f64::from(*r) - f64::from(*t));
            }
        }
    }
    let (m, s) = mean_std(&errors);
    assert!(
        m.abs() < 4.0 * 0.05 / (errors.len() as f64).sqrt(),
        "mean {m}"
    );
    assert!((s - 0.05).abs() < 0.003, "std {s}");
    let frac = dropouts as f64 / total as f64;
    assert!((frac - 0.1).abs() < 0.015, "dropouts {frac}");
}

#[test]
fn sonar_ring_reports_the_nearest_echo_in_each_cone() {
    let w = room();
    let p = SonarParams {
        range_noise_std_m: 0.0,
        ..SonarParams::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = sonar_ring(
        &Scene::world_only(&w),
        &Pose2::new(5.0, 6.5, 0.0),
        &p,
        7,
        &mut rng,
    );
    assert_eq!(s.readings.len(), 16);
    // Transducer 0 looks along +x from x = 5.2: the wall is 4.75 m away, the cone's
    // slanted rays are longer, so the echo is the perpendicular distance.
    let (mount, r0) = s.readings[0];
    assert!((mount.x_m - 0.2).abs() < 1e-12 && mount.theta_rad == 0.0);
    assert!((f64::from(r0) - 4.75).abs() < 1e-4, "{r0}");
    // Transducer 4 looks along +y: wall 9.95 - 6.7 = 3.25 m.
    assert!(
        (f64::from(s.readings[4].1) - 3.25).abs() < 1e-4,
        "{}",
        s.readings[4].1
    );
    // Transducer 12 looks along -y: 6.3 - 0.05 = 6.25 m is beyond 5 m, no echo.
    assert!(s.readings[12].1.is_infinite());
}

#[test]
fn odometry_drift_follows_the_four_noise_terms() {
    let p = OdometryParams {
        a1_rot_from_rot: 0.02,
        a2_rot_from_trans: 0.0006,
        a3_trans_from_trans: 0.0004,
        a4_trans_from_rot: 0.0009,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let n = 4000;
    let (mut trans, mut heading, mut spin_heading, mut spin_trans) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        // 1 m straight: translation variance a3, heading variance 2 a2.
        let mut odo = Odometry::new(p, Pose2::new(3.0, 1.0, 0.5));
        let moved = Pose2::new(3.0 + 0.5f64.cos(), 1.0 + 0.5f64.sin(), 0.5);
        let r = odo.read(&moved, 1, &mut rng).odom_from_robot;
        trans.push(r.x_m.hypot(r.y_m) * r.x_m.signum());
        heading.push(r.theta_rad);
        // A quarter turn in place: heading variance a1 (π/2)², translation variance a4 (π/2)².
        let mut odo = Odometry::new(p, Pose2::IDENTITY);
        let r = odo
            .read(
                &Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
                1,
                &mut rng,
            )
            .odom_from_robot;
        spin_heading.push(r.theta_rad);
        spin_trans.push(r.x_m.hypot(r.y_m));
    }
    let q = std::f64::consts::FRAC_PI_2.powi(2);
    let check = |name: &str, v: &[f64], mean: f64, var: f64| {
        let (m, s) = mean_std(v);
        assert!(
            (m - mean).abs() < 4.0 * (var / n as f64).sqrt(),
            "{name}: mean {m} vs {mean}"
        );
        assert!(
            (s * s / var - 1.0).abs() < 0.1,
            "{name}: var {} vs {var}",
            s * s
        );
    };
    check("trans", &trans, 1.0, p.a3_trans_from_trans);
    check("heading", &heading, 0.0, 2.0 * p.a2_rot_from_trans);
    check(
        "spin heading",
        &spin_heading,
        std::f64::consts::FRAC_PI_2,
        p.a1_rot_from_rot * q,
    );
    // |N(0, σ²)| has mean σ √(2/π).
    let (m, _) = mean_std(&spin_trans);
    let sigma = (p.a4_trans_from_rot * q).sqrt();
    assert!(
        (m / (sigma * (2.0 / std::f64::consts::PI).sqrt()) - 1.0).abs() < 0.05,
        "spin trans {m}"
    );
    // Drift accumulates: odometry of a square drive is off, but not wildly.
    let mut odo = Odometry::new(OdometryParams::default(), Pose2::IDENTITY);
    let mut truth = Pose2::IDENTITY;
    for k in 0..400 {
        truth = truth.compose(&Pose2::new(
            0.05,
            0.0,
            if k % 100 == 99 {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            },
        ));
        odo.read(&truth, k, &mut rng);
    }
    let end = odo.read(&truth, 400, &mut rng).odom_from_robot;
    let err = end.x_m.hypot(end.y_m);
    // With the default terms each 90° turn carries σ ≈ √a1 · π/2 ≈ 0.16 rad of heading
    // error, so after 20 m and four turns a metre or three of closing error is expected
    // (one seeded sample: 2.1 m); ten metres would mean the noise is out of scale.
    assert!(
        err > 1e-4 && err < 6.0,
        "square drive closes within {err} m"
    );
}

#[test]
fn gyro_mean_is_rate_plus_bias() {
    let p = GyroParams {
        noise_std_radps: 0.005,
        bias_radps: 0.01,
        bias_walk_radps_per_sqrt_s: 0.0,
    };
    let mut gyro = Gyro::new(p);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for rate in [0.0, 0.7] {
        let v: Vec<f64> = (0..2000)
            .map(|k| gyro.read(rate, 0.01, k, &mut rng).yaw_rate_radps)
            .collect();
        let (m, s) = mean_std(&v);
        assert!(
            (m - rate - 0.01).abs() < 4.0 * 0.005 / 2000f64.sqrt(),
            "rate {rate}: mean {m}"
        );
        assert!((s - 0.005).abs() < 0.0005, "std {s}");
    }
    // A bias random walk moves the bias, and readings follow it.
    let mut walking = Gyro::new(GyroParams {
        bias_walk_radps_per_sqrt_s: 0.01,
        ..p
    });
    for k in 0..10_000 {
        walking.read(0.0, 0.01, k, &mut rng);
    }
    assert_ne!(walking.bias_radps(), 0.01);
}

#[test]
fn camera_sees_objects_in_view_with_line_of_sight_and_they_locate_back() {
    let mut w = room();
    let victim = ObjectOfInterest {
        id: 7,
        kind: ObjectKind::Victim,
        x_m: 6.0,
        y_m: 5.5,
        radius_m: 0.25,
        height_m: 0.3,
    };
    let beside = ObjectOfInterest {
        id: 8,
        x_m: 2.0,
        y_m: 9.0,
        ..victim.clone()
    };
    let far = ObjectOfInterest {
        id: 9,
        x_m: 9.5,
        y_m: 1.0,
        ..victim.clone()
    };
    let objects = [victim.clone(), beside, far];
    let p = CameraParams {
        max_range_m: 6.0,
        ..CameraParams::default()
    };
    let robot = Pose2::new(2.0, 5.0, 0.0);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let seen = camera_detections(&Scene::world_only(&w), &robot, &objects, &p, 99, &mut rng);
    assert_eq!(
        seen.len(),
        1,
        "only the victim ahead: the others are out of view or range"
    );
    let d = &seen[0];
    assert_eq!(
        (d.truth_id, d.kind, d.stamp_ns),
        (7, ObjectKind::Victim, 99)
    );
    assert_eq!(d.edge_points_px.len(), p.edge_points);
    let e = fit_ellipse(&d.edge_points_px).unwrap();
    let noise = LocateNoise::from_pixel_noise(p.pixel_noise_std_px, d.edge_points_px.len());
    let est = locate(
        &e,
        &p.intrinsics(),
        &p.robot_from_camera,
        d.object_width_m,
        &robot,
        &noise,
    )
    .unwrap();
    let err = (est.position_m[0] - 6.0).hypot(est.position_m[1] - 5.5);
    assert!(err < 0.15, "located {:?}, {err} m off", est.position_m);
    // Mahalanobis distance of the truth is plausible for the stated covariance.
    let c = est.covariance_m2;
    let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
    let (dx, dy) = (6.0 - est.position_m[0], 5.5 - est.position_m[1]);
    let d2 = (c[1][1] * dx * dx - 2.0 * c[0][1] * dx * dy + c[0][0] * dy * dy) / det;
    assert!(d2 < 13.8, "truth at Mahalanobis² {d2} (99.9 % gate 13.8)");
    // A wall between robot and victim hides it.
    w.fill_cells(80, 1, 82, 199, Cell::Wall);
    assert!(
        camera_detections(&Scene::world_only(&w), &robot, &objects, &p, 100, &mut rng).is_empty()
    );
}
