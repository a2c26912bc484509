//! The relation metric on hand-computed cases.

use std::path::Path;

use meshslam_sim::metrics::relations::{MeanStd, Relation, Stamped, evaluate, parse_relations};
use meshslam_slam::Pose2;

#[test]
fn parses_the_benchmark_format_and_names_bad_lines() {
    let text = "976052905.167303 976052911.885496 -0.056990 -0.128430 0.000000 0.000000 0.000000 -1.682210\n\n";
    let r = parse_relations(text.as_bytes(), Path::new("x.relations")).unwrap();
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].t1_ns, 976_052_905_167_303_000);
    assert_eq!(r[0].t2_ns, 976_052_911_885_496_000);
    assert!((r[0].t1_from_t2.theta_rad + 1.682_21).abs() < 1e-12);
    let e = parse_relations("1 2 3 4 5 6 7\n".as_bytes(), Path::new("x.relations")).unwrap_err();
    assert!(e.to_string().starts_with("x.relations:1: 7 fields"), "{e}");
    let e = parse_relations(
        "1 2 3 4 5 6 7 8\n1 2 a 4 5 6 7 8\n".as_bytes(),
        Path::new("x"),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("x:2: x is not a finite number"),
        "{e}"
    );
}

#[test]
fn sample_std_uses_n_minus_one() {
    let m = MeanStd::of(&[1.0, 2.0, 3.0, 4.0]);
    assert!((m.mean - 2.5).abs() < 1e-15);
    // Σ(v-mean)² = 5, / (n-1 = 3) -> sqrt(5/3)
    assert!((m.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    assert_eq!(MeanStd::of(&[7.0]).std, 0.0);
}

#[test]
fn errors_are_relative_pose_differences_with_wrapped_angle() {
    // Estimated trajectory: three poses. Robot turns left by 90° and moves.
    let stamps = [1_000_000_000u64, 2_000_000_000, 3_000_000_000];
    let poses = [
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2),
        Pose2::new(1.0, 2.0, 3.1),
    ];
    let traj = Stamped {
        stamps_ns: &stamps,
        poses: &poses,
    };
    // Relation 1 (t=1 -> t=2): estimated relative pose is (1, 0, 90°). Ground truth (1.3, 0.4, 80°)
    // -> error (0.3, 0.4, -10°): |t| = 0.5, |θ| = 10°.
    // Relation 2 (t=2 -> t=3): estimated relative pose: p2⁻¹ p3 = (2, 0, 3.1 - π/2).
    // Ground truth (2, 0, 3.1 - π/2 + 0.2 - 2π) tests the wrap -> |θ| = 0.2 rad.
    // Relation 3 references a stamp 20 ms off -> unmatched at 10 ms tolerance.
    let rels = [
        Relation {
            t1_ns: stamps[0],
            t2_ns: stamps[1],
            t1_from_t2: Pose2 {
                x_m: 1.3,
                y_m: 0.4,
                theta_rad: 80f64.to_radians(),
            },
        },
        Relation {
            t1_ns: stamps[1] + 3_000_000, // 3 ms off: nearest match
            t2_ns: stamps[2],
            t1_from_t2: Pose2 {
                x_m: 2.0,
                y_m: 0.0,
                theta_rad: 3.1 - std::f64::consts::FRAC_PI_2 + 0.2 - std::f64::consts::TAU,
            },
        },
        Relation {
            t1_ns: stamps[0] + 20_000_000,
            t2_ns: stamps[2],
            t1_from_t2: Pose2::IDENTITY,
        },
    ];
    let rep = evaluate(traj, &rels, 10_000_000);
    assert_eq!(rep.relations, 3);
    assert_eq!(rep.matched, 2);
    assert!((rep.max_stamp_gap_s - 0.003).abs() < 1e-12);
    let t = [0.5, 0.0];
    let r = [10.0, 0.2f64.to_degrees()];
    assert!((rep.errors[0].translation_m() - 0.5).abs() < 1e-12);
    assert!(rep.errors[1].translation_m() < 1e-12);
    assert!((rep.errors[0].rotation_deg() - 10.0).abs() < 1e-9);
    assert!((rep.errors[1].rotation_deg() - r[1]).abs() < 1e-9);
    assert!((rep.translation_m.mean - 0.25).abs() < 1e-12);
    assert!((rep.translation_m.std - (0.125f64).sqrt()).abs() < 1e-12);
    assert!((rep.translation_squared_m2.mean - (t[0] * t[0] + t[1] * t[1]) / 2.0).abs() < 1e-12);
    assert!((rep.rotation_deg.mean - (r[0] + r[1]) / 2.0).abs() < 1e-9);
    assert!((rep.rotation_squared_deg2.mean - (r[0] * r[0] + r[1] * r[1]) / 2.0).abs() < 1e-7);
    assert!((rep.max_translation_m - 0.5).abs() < 1e-12);
}

#[test]
fn a_perfect_trajectory_scores_zero() {
    let stamps: Vec<u64> = (0..50).map(|i| i * 100_000_000).collect();
    let poses: Vec<Pose2> = (0..50)
        .map(|i| {
            Pose2::new(
                f64::from(i) * 0.1,
                (f64::from(i) * 0.3).sin(),
                f64::from(i) * 0.2,
            )
        })
        .collect();
    let rels: Vec<Relation> = (0..49)
        .map(|i| Relation {
            t1_ns: stamps[i],
            t2_ns: stamps[i + 1],
            t1_from_t2: poses[i].between(&poses[i + 1]),
        })
        .collect();
    let rep = evaluate(
        Stamped {
            stamps_ns: &stamps,
            poses: &poses,
        },
        &rels,
        0,
    );
    assert_eq!(rep.matched, 49);
    assert!(rep.translation_m.mean < 1e-12 && rep.rotation_deg.mean < 1e-9);
}

#[test]
fn trajectory_stamps_may_be_out_of_order() {
    // Same poses as a perfect trajectory, stored with the stamps permuted together.
    let stamps = [3_000u64, 1_000, 2_000];
    let poses = [
        Pose2::new(2.0, 0.0, 0.0),
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(1.0, 0.0, 0.0),
    ];
    let rels = [
        Relation {
            t1_ns: 1_000,
            t2_ns: 3_000,
            t1_from_t2: Pose2::new(2.0, 0.0, 0.0),
        },
        Relation {
            t1_ns: 2_000,
            t2_ns: 1_000,
            t1_from_t2: Pose2::new(-1.0, 0.0, 0.0),
        },
    ];
    let rep = evaluate(
        Stamped {
            stamps_ns: &stamps,
            poses: &poses,
        },
        &rels,
        0,
    );
    assert_eq!(rep.matched, 2);
    assert!(rep.translation_m.mean < 1e-12, "{:?}", rep.errors);
}
