//! The `merge` command on a prefix of the intel log: three consecutive segments run as
//! robots that start at unknown poses, merged; the merged trajectory scored with the
//! relation metric next to the single-robot run over the same prefix. The full log is a
//! benchmark (docs/benchmarks.md), not a test.

use meshslam_sim::merge_cmd::{MergeArgs, run};

use crate::datasets::dataset_file;

/// Scans of the prefix (about a sixth of the log; the segments revisit each other's
/// corridors). 34 s in debug on an idle machine.
const PREFIX_SCANS: usize = 2400;

#[test]
fn intel_prefix_in_three_segments_merges_within_1_5x_of_the_single_robot() {
    let (Some(bag), Some(rel)) = (
        dataset_file("merge", "intel/intel.orig.bag"),
        dataset_file("merge", "intel/intel.relations"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut args = MergeArgs::new(bag);
    args.relations = Some(rel);
    args.out = Some(dir.path().to_owned());
    args.max_scans = Some(PREFIX_SCANS);
    let report = run(&args).unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&report).unwrap());
    assert_eq!(report.robots.len(), 3);
    assert!(
        report.robots.iter().all(|r| r.connected),
        "every segment joins the global frame: {:?}",
        report.robots
    );
    let single = report.single.as_ref().unwrap();
    let merged = report.merged.as_ref().unwrap();
    assert!(merged.matched > 0 && merged.matched == single.matched);
    let ratio = report.ratio_translation.unwrap();
    assert!(ratio <= 1.5, "merged {merged:?} vs single {single:?}");
    assert!(dir.path().join("trajectory.txt").is_file());
    assert!(dir.path().join("map.png").is_file());
    assert_eq!(report.version_digest.len(), 64);
    // The merge keeps every segment's own accuracy.
    for robot in &report.robots {
        let (alone, merged) = (
            robot.alone.as_ref().unwrap(),
            robot.merged_within.as_ref().unwrap(),
        );
        assert!(
            merged.translation_m.mean <= 1.2 * alone.translation_m.mean + 0.005,
            "robot {}: alone {alone:?}, merged {merged:?}",
            robot.robot
        );
    }
    // Checked against the single run, no accepted match is wrong.
    let audit = report.audit.as_ref().unwrap();
    assert_eq!(audit.counts.accepted_wrong, 0, "{:?}", audit.counts);
    assert!(dir.path().join("audit.json").is_file());
}

/// A second run with the first run's match cache matches nothing again and ends with the
/// same digest; a cache file that is not one is an error naming the file.
#[test]
fn the_match_cache_replays_the_matching() {
    let Some(bag) = dataset_file("merge", "intel/intel.orig.bag") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("matches.json");
    let mut args = MergeArgs::new(bag);
    args.max_scans = Some(600);
    args.skip_single = true;
    args.match_cache = Some(cache.clone());
    args.out = Some(dir.path().join("first"));
    let first = run(&args).unwrap();
    assert!(cache.is_file());
    args.out = Some(dir.path().join("second"));
    let second = run(&args).unwrap();
    assert_eq!(second.version_digest, first.version_digest);
    assert_eq!(second.pairs_tried, first.pairs_tried);
    assert_eq!(second.pairs_from_cache, second.pairs_tried);
    std::fs::write(&cache, "{\"version\": 1, \"nonsense\": true}").unwrap();
    let err = format!("{:#}", run(&args).unwrap_err());
    assert!(
        err.contains("matches.json") && err.contains("not a merge match cache"),
        "{err}"
    );
}
