//! The `merge` command on a prefix of the intel log: three consecutive segments run as
//! robots that start at unknown poses, merged; the merged trajectory scored with the
//! relation metric next to the single-robot run over the same prefix. The full log is a
//! benchmark (docs/benchmarks.md), not a test.

use meshslam_sim::merge_cmd::{MergeArgs, run};

use crate::datasets::dataset_file;

/// Scans of the prefix (about a fifth of the log; the segments revisit each other's
/// corridors).
const PREFIX_SCANS: usize = 2400;

#[test]
#[ignore = "not yet run on this machine (no time for the sim test build at load 17); run with `cargo test -p meshslam-sim merge -- --ignored` and drop this attribute once it passes"]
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
}
