//! The `slam` command end to end on the first 500 scans of the intel log: the real engine,
//! every output file, and the relations among those scans scored.

use meshslam_sim::slam_cmd::{SlamArgs, run};

use crate::datasets::dataset_file;

fn args(
    input: std::path::PathBuf,
    relations: std::path::PathBuf,
    out: &std::path::Path,
    odometry_only: bool,
) -> SlamArgs {
    SlamArgs {
        input,
        relations: Some(relations),
        out: Some(out.to_owned()),
        odometry_only,
        skip_malformed: false,
        skip_scans: 0,
        max_scans: Some(500),
        match_tolerance_ms: 10.0,
        order: meshslam_sim::dataset::EventOrder::Stamp,
        config: None,
        seed: 0,
        seeds: None,
        fail_above_m: 0.1,
    }
}

#[test]
fn intel_excerpt_through_the_engine_writes_all_outputs_and_scores_well() {
    let (Some(bag), Some(rel)) = (
        dataset_file("end_to_end", "intel/intel.orig.bag"),
        dataset_file("end_to_end", "intel/intel.relations"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let report = run(&args(bag.clone(), rel.clone(), dir.path(), false)).unwrap();
    assert_eq!(report.scans, 500);
    assert_eq!(report.engine, "meshslam");

    let traj = std::fs::read_to_string(dir.path().join("trajectory.txt")).unwrap();
    let lines: Vec<&str> = traj.lines().collect();
    assert_eq!(lines.len(), 500);
    assert!(lines[0].starts_with("976052857."), "{}", lines[0]);
    assert_eq!(lines[0].split_whitespace().count(), 4);
    let pgm = std::fs::read(dir.path().join("map.pgm")).unwrap();
    assert!(pgm.starts_with(b"P5\n"));
    assert!(
        pgm.contains(&0) && pgm.contains(&254) && pgm.contains(&205),
        "map has occupied, free and unknown cells"
    );
    let yaml = std::fs::read_to_string(dir.path().join("map.yaml")).unwrap();
    assert!(yaml.contains("image: map.pgm") && yaml.contains("negate: 0"));
    assert!(dir.path().join("map.png").is_file());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("metrics.json")).unwrap())
            .unwrap();
    assert_eq!(json["scans"], 500);
    assert!(json["peak_rss_bytes"].as_u64().unwrap() > 0);
    assert!(json["engine_stats"]["nodes"].as_u64().unwrap() == 500);

    let m = report.relations.unwrap();
    // The intel relations whose both stamps fall in the first 500 scans.
    assert!(m.matched >= 30, "{} relations matched", m.matched);
    eprintln!(
        "intel first 500 scans: {} relations, {:.4} ± {:.4} m, {:.3} ± {:.3} deg",
        m.matched,
        m.translation_m.mean,
        m.translation_m.std,
        m.rotation_deg.mean,
        m.rotation_deg.std
    );
    // GMapping scores 0.070 m on the whole log; on this short stretch a working engine does
    // better. A broken matcher or a frame mix-up gives decimetres.
    assert!(
        m.translation_m.mean < 0.08,
        "translation {} m",
        m.translation_m.mean
    );
    assert!(
        m.rotation_deg.mean < 1.5,
        "rotation {} deg",
        m.rotation_deg.mean
    );
}

#[test]
fn seeds_benchmark_runs_each_seed_like_a_single_run_and_summarizes() {
    let (Some(bag), Some(rel)) = (
        dataset_file("end_to_end", "intel/intel.orig.bag"),
        dataset_file("end_to_end", "intel/intel.relations"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut single = args(bag.clone(), rel.clone(), &dir.path().join("single"), false);
    single.max_scans = Some(300);
    single.seed = 1;
    run(&single).unwrap();
    let mut multi = args(bag, rel, &dir.path().join("multi"), false);
    multi.max_scans = Some(300);
    multi.seeds = Some(meshslam_sim::slam_cmd::seeds::SeedList(vec![0, 1]));
    let report = meshslam_sim::slam_cmd::seeds::run(&multi).unwrap();
    assert_eq!(report.seeds.len(), 2);
    // The log read once and reused gives the same bytes as a run of its own.
    let one = std::fs::read(dir.path().join("single/trajectory.txt")).unwrap();
    let same = std::fs::read(dir.path().join("multi/seed-1/trajectory.txt")).unwrap();
    assert_eq!(
        one, same,
        "seed 1 in the benchmark differs from seed 1 alone"
    );
    let other = std::fs::read(dir.path().join("multi/seed-0/trajectory.txt")).unwrap();
    assert_ne!(one, other, "seeds 0 and 1 gave the same trajectory");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("multi/seeds.json")).unwrap())
            .unwrap();
    let errors: Vec<f64> = json["seeds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["translation_m"].as_f64().unwrap())
        .collect();
    let worst = errors.iter().copied().fold(f64::MIN, f64::max);
    assert_eq!(json["worst_m"].as_f64(), Some(worst));
    assert!((json["mean_m"].as_f64().unwrap() - (errors[0] + errors[1]) / 2.0).abs() < 1e-12);
    assert_eq!(
        json["failed"].as_u64(),
        Some(errors.iter().filter(|&&e| e > 0.1).count() as u64)
    );
}
