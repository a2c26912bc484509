//! The landmark FastSLAM command on the real MR.CLAM dataset 6 (skipped, loudly, when
//! `../shared/datasets/mrclam/MRCLAM_Dataset6` is missing): each robot alone must beat
//! odometry dead reckoning on ATE, and the command must write its outputs.

use meshslam_sim::dataset::datasets_dir;
use meshslam_sim::landmark_cmd::{LandmarkArgs, run};

#[test]
fn mrclam6_filter_beats_odometry_for_every_robot() {
    let Some(dir) = datasets_dir().map(|d| d.join("mrclam").join("MRCLAM_Dataset6")) else {
        eprintln!(
            "SKIPPED mrclam6_filter_beats_odometry_for_every_robot: no datasets folder (set MESHSLAM_DATASETS or put shared/datasets beside the repo)"
        );
        return;
    };
    if !dir.is_dir() {
        eprintln!(
            "SKIPPED mrclam6_filter_beats_odometry_for_every_robot: {} is missing",
            dir.display()
        );
        return;
    }
    let out = tempfile::tempdir().unwrap();
    let args = LandmarkArgs {
        dir,
        robot: "all".to_owned(),
        out: Some(out.path().to_owned()),
        seed: 0,
        particles: None,
        options: None,
    };
    let report = run(&args).unwrap();
    assert_eq!(report.robots.len(), 5);
    let (mut filter_sum, mut odometry_sum) = (0.0, 0.0);
    for r in &report.robots {
        let filter = r.filter.expect("filter ATE");
        let odometry = r.odometry.expect("odometry ATE");
        eprintln!(
            "robot {}: ATE filter {:.3} m (best-fit {:.3}), odometry {:.3} m (best-fit {:.3}), {} matched",
            r.robot,
            filter.start_aligned.rmse_m,
            filter.best_fit.rmse_m,
            odometry.start_aligned.rmse_m,
            odometry.best_fit.rmse_m,
            filter.start_aligned.matched
        );
        assert!(
            filter.start_aligned.matched > 500,
            "robot {}: too few matched stamps",
            r.robot
        );
        assert!(
            filter.start_aligned.rmse_m < odometry.start_aligned.rmse_m,
            "robot {}",
            r.robot
        );
        assert!(
            filter.best_fit.rmse_m < odometry.best_fit.rmse_m,
            "robot {}",
            r.robot
        );
        assert_eq!(
            r.landmarks_mapped, 15,
            "robot {}: every landmark is seen",
            r.robot
        );
        // Robots are seen by each other: those detections are counted, not used.
        assert!(r.observations.robot > 0 && r.observations.landmark > 0);
        filter_sum += filter.start_aligned.rmse_m;
        odometry_sum += odometry.start_aligned.rmse_m;
        let robot_dir = out.path().join(format!("robot{}", r.robot));
        for file in [
            "trajectory.txt",
            "trajectory_online.txt",
            "odometry.txt",
            "landmarks.txt",
        ] {
            assert!(
                robot_dir.join(file).is_file(),
                "{file} missing for robot {}",
                r.robot
            );
        }
    }
    // Over the five robots the filter at least halves dead reckoning's error.
    assert!(
        filter_sum < 0.5 * odometry_sum,
        "filter {filter_sum} vs odometry {odometry_sum}"
    );
    // Robot 1's ground truth ends about 115 s before its odometry: only that part counts.
    let r1 = &report.robots[0];
    assert!(
        r1.filter.unwrap().start_aligned.matched
            < report.robots[2].filter.unwrap().start_aligned.matched
    );
    let metrics = std::fs::read_to_string(out.path().join("metrics.json")).unwrap();
    assert!(metrics.contains("\"start_aligned\"") && metrics.contains("\"best_fit\""));
}

#[test]
fn landmark_command_rejects_a_bad_robot_and_missing_folder() {
    let out = tempfile::tempdir().unwrap();
    let mut args = LandmarkArgs {
        dir: out.path().join("nope"),
        robot: "7".to_owned(),
        out: Some(out.path().to_owned()),
        seed: 0,
        particles: None,
        options: None,
    };
    let err = run(&args).unwrap_err().to_string();
    assert!(err.contains("--robot") && err.contains('7'), "{err}");
    args.robot = "2".to_owned();
    let err = format!("{:#}", run(&args).unwrap_err());
    assert!(err.contains("Barcodes.dat"), "{err}");
}

#[test]
fn same_seed_same_trajectory_bytes_on_real_data() {
    let Some(dir) = datasets_dir().map(|d| d.join("mrclam").join("MRCLAM_Dataset6")) else {
        eprintln!("SKIPPED same_seed_same_trajectory_bytes_on_real_data: no datasets folder");
        return;
    };
    if !dir.is_dir() {
        eprintln!(
            "SKIPPED same_seed_same_trajectory_bytes_on_real_data: {} is missing",
            dir.display()
        );
        return;
    }
    let run_once = |seed: u64| {
        let out = tempfile::tempdir().unwrap();
        let args = LandmarkArgs {
            dir: dir.clone(),
            robot: "4".to_owned(),
            out: Some(out.path().to_owned()),
            seed,
            particles: None,
            options: None,
        };
        run(&args).unwrap();
        std::fs::read(out.path().join("robot4").join("trajectory.txt")).unwrap()
    };
    let (a, b, c) = (run_once(9), run_once(9), run_once(10));
    assert!(!a.is_empty());
    assert_eq!(a, b, "same seed, different bytes");
    assert_ne!(a, c, "the seed has no effect");
}
