//! The landmark FastSLAM command on the real MR.CLAM dataset 6 (skipped, loudly, when
//! `../shared/datasets/mrclam/MRCLAM_Dataset6` is missing): each robot alone must beat
//! odometry dead reckoning on ATE, and the command must write its outputs.

use meshslam_sim::dataset::datasets_dir;
use meshslam_sim::landmark_cmd::{LandmarkArgs, Mode, run};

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
        out: Some(out.path().to_owned()),
        ..LandmarkArgs::new(dir)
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
        robot: "7".to_owned(),
        out: Some(out.path().to_owned()),
        ..LandmarkArgs::new(out.path().join("nope"))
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
            robot: "4".to_owned(),
            out: Some(out.path().to_owned()),
            seed,
            ..LandmarkArgs::new(dir.clone())
        };
        run(&args).unwrap();
        std::fs::read(out.path().join("robot4").join("trajectory.txt")).unwrap()
    };
    let (a, b, c) = (run_once(9), run_once(9), run_once(10));
    assert!(!a.is_empty());
    assert_eq!(a, b, "same seed, different bytes");
    assert_ne!(a, c, "the seed has no effect");
}

fn mrclam6(test: &str) -> Option<std::path::PathBuf> {
    let Some(dir) = datasets_dir().map(|d| d.join("mrclam").join("MRCLAM_Dataset6")) else {
        eprintln!(
            "SKIPPED {test}: no datasets folder (set MESHSLAM_DATASETS or put shared/datasets beside the repo)"
        );
        return None;
    };
    if !dir.is_dir() {
        eprintln!("SKIPPED {test}: {} is missing", dir.display());
        return None;
    }
    Some(dir)
}

/// Issue 4: the five robots together, landmark maps shared through the (simulated) mesh.
#[test]
fn mrclam6_together_shares_landmarks_and_is_scored_beside_alone() {
    let Some(dir) = mrclam6("mrclam6_together_shares_landmarks_and_is_scored_beside_alone") else {
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let args = LandmarkArgs {
        out: Some(out.path().to_owned()),
        mode: Mode::Both,
        ..LandmarkArgs::new(dir.clone())
    };
    let report = run(&args).unwrap();
    let together = report.together.as_ref().expect("together run");
    assert_eq!(report.robots.len(), 5);
    assert_eq!(together.robots.len(), 5);
    assert_eq!(report.comparison.len(), 5);
    // About 900 s of log at one exchange a second.
    assert!(together.exchanges > 800, "{}", together.exchanges);
    let sent: u64 = together.traffic.iter().map(|t| t.messages_sent).sum();
    for t in &together.traffic {
        assert!(t.messages_sent > 700 && t.bytes_sent > 100_000, "{t:?}");
        // No loss: every robot receives every other robot's messages, all decode.
        assert_eq!(t.messages_received, sent - t.messages_sent, "{t:?}");
        assert_eq!((t.messages_lost, t.decode_errors, t.stale), (0, 0, 0));
        assert_eq!(t.landmarks_held, 4 * 15, "{t:?}");
    }
    let (mut alone_sum, mut together_sum) = (0.0, 0.0);
    for (a, t) in report.robots.iter().zip(&together.robots) {
        let (fa, ft) = (a.filter.unwrap(), t.filter.unwrap());
        eprintln!(
            "robot {}: ATE alone {:.3} m (best-fit {:.3}), together {:.3} m (best-fit {:.3}); landmarks alone {:.3} m, together {:.3} m",
            a.robot,
            fa.start_aligned.rmse_m,
            fa.best_fit.rmse_m,
            ft.start_aligned.rmse_m,
            ft.best_fit.rmse_m,
            a.landmarks_start_aligned.unwrap().rmse_m,
            t.landmarks_start_aligned.unwrap().rmse_m,
        );
        assert_eq!(fa.start_aligned.matched, ft.start_aligned.matched);
        assert!(ft.start_aligned.rmse_m < t.odometry.unwrap().start_aligned.rmse_m);
        assert_eq!(t.landmarks_mapped, 15);
        alone_sum += fa.start_aligned.rmse_m;
        together_sum += ft.start_aligned.rmse_m;
    }
    // Seed 0 (docs/benchmarks.md): together beats alone on the five robots' mean.
    assert!(
        together_sum < alone_sum,
        "together {together_sum} vs alone {alone_sum}"
    );
    for r in 1..=5 {
        let file = out
            .path()
            .join("together")
            .join(format!("robot{r}"))
            .join("trajectory.txt");
        assert!(file.is_file(), "{}", file.display());
    }
    let metrics = std::fs::read_to_string(out.path().join("metrics.json")).unwrap();
    assert!(metrics.contains("\"comparison\"") && metrics.contains("\"bytes_sent\""));
}

/// Same seed, same bytes together; and with every message lost, together is exactly alone.
#[test]
fn mrclam6_together_is_deterministic_and_total_loss_is_alone() {
    let Some(dir) = mrclam6("mrclam6_together_is_deterministic_and_total_loss_is_alone") else {
        return;
    };
    let run_once = |mode: Mode, loss: f64| {
        let out = tempfile::tempdir().unwrap();
        let args = LandmarkArgs {
            out: Some(out.path().to_owned()),
            mode,
            loss,
            seed: 3,
            ..LandmarkArgs::new(dir.clone())
        };
        let report = run(&args).unwrap();
        let sub = if mode == Mode::Alone { "" } else { "together" };
        let bytes: Vec<Vec<u8>> = (1..=5)
            .map(|r| {
                std::fs::read(
                    out.path()
                        .join(sub)
                        .join(format!("robot{r}"))
                        .join("trajectory.txt"),
                )
                .unwrap()
            })
            .collect();
        (report, bytes)
    };
    let (first, a) = run_once(Mode::Together, 0.3);
    let (_, b) = run_once(Mode::Together, 0.3);
    assert_eq!(a, b, "same seed, different bytes");
    let traffic = &first.together.as_ref().unwrap().traffic;
    let lost: u64 = traffic.iter().map(|t| t.messages_lost).sum();
    let received: u64 = traffic.iter().map(|t| t.messages_received).sum();
    let fraction = lost as f64 / (lost + received) as f64;
    assert!((0.25..0.35).contains(&fraction), "loss {fraction}");
    let (_, none) = run_once(Mode::Together, 1.0);
    let (_, alone) = run_once(Mode::Alone, 0.0);
    assert_eq!(none, alone, "nothing delivered must be exactly alone");
    assert_ne!(a, alone, "sharing changed nothing");
}

#[test]
fn together_needs_every_robot_and_valid_exchange_options() {
    let out = tempfile::tempdir().unwrap();
    let mut args = LandmarkArgs {
        robot: "2".to_owned(),
        mode: Mode::Together,
        out: Some(out.path().to_owned()),
        ..LandmarkArgs::new(out.path().join("nope"))
    };
    let err = run(&args).unwrap_err().to_string();
    assert!(err.contains("--robot"), "{err}");
    args.robot = "all".to_owned();
    args.loss = 1.5;
    let err = run(&args).unwrap_err().to_string();
    assert!(err.contains("--loss"), "{err}");
    args.loss = 0.0;
    args.exchange_period_s = 0.0;
    let err = run(&args).unwrap_err().to_string();
    assert!(err.contains("--exchange-period-s"), "{err}");
}
