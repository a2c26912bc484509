//! Tests on the real benchmark logs in `../shared/datasets` (skipped, loudly, when the
//! folder is missing).

use std::path::PathBuf;

use meshslam_sim::dataset::{
    EventOrder, ReadOptions, SensorEvent, count_backwards, datasets_dir, read_log,
};
use meshslam_sim::metrics::relations::{Stamped, evaluate, read_relations};
use meshslam_sim::slam_cmd::{interpolate_odometry, scan_stamps};
use meshslam_slam::OdometryInput;

/// The dataset file, or `None` after printing a visible SKIPPED marker.
pub fn dataset_file(test: &str, rel: &str) -> Option<PathBuf> {
    let Some(dir) = datasets_dir() else {
        eprintln!(
            "SKIPPED {test}: datasets folder not found (set MESHSLAM_DATASETS or put shared/datasets beside the repo)"
        );
        return None;
    };
    let p = dir.join(rel);
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("SKIPPED {test}: {} is missing", p.display());
        None
    }
}

#[test]
fn intel_bag_matches_the_readme_and_the_derived_carmen_log() {
    let (Some(bag), Some(clf)) = (
        dataset_file("intel_bag", "intel/intel.orig.bag"),
        dataset_file("intel_bag", "intel/intel.from-bag.log.gz"),
    ) else {
        return;
    };
    let log = read_log(&bag, ReadOptions::default()).unwrap();
    assert_eq!(log.meta.num_scans, 13631);
    assert_eq!(log.meta.num_odometry, 26915);
    assert!(
        log.meta.laser_offset_source.starts_with("/tf_static"),
        "{}",
        log.meta.laser_offset_source
    );
    let stamps: Vec<u64> = log.events.iter().map(SensorEvent::stamp_ns).collect();
    assert!(
        stamps.windows(2).all(|w| w[0] <= w[1]),
        "events in stamp order"
    );
    // In seq order stamps run backwards 631 times among the scans and 602 times among the
    // odometry messages (by ~0.4 s). Default order: merged by stamp.
    assert_eq!(log.meta.out_of_order_stamps, 631 + 602);
    assert_eq!(log.meta.repaired_stamps, 0);
    assert_eq!(count_backwards(&log.scan_stamps_ns), 0);
    // Record order: seq order kept, stamps repaired for the engine, originals kept.
    let record = read_log(
        &bag,
        ReadOptions {
            order: EventOrder::Record,
            ..ReadOptions::default()
        },
    )
    .unwrap();
    assert!(
        record.meta.repaired_stamps >= 1233,
        "{}",
        record.meta.repaired_stamps
    );
    assert_eq!(record.scan_stamps_ns.len(), 13631);
    assert_eq!(count_backwards(&record.scan_stamps_ns), 631);
    let rs: Vec<u64> = record.events.iter().map(SensorEvent::stamp_ns).collect();
    assert!(rs.windows(2).all(|w| w[0] <= w[1]));
    let first = log.scans().next().unwrap();
    assert_eq!(first.ranges_m.len(), 180);
    // The bag's LaserScan says angle_min -90°, angle_max +90° over 180 beams, so its
    // increment is 180°/179 (the README's "1°" is the CARMEN convention, which the CARMEN
    // reader follows: 180 beams from -90° in 1° steps, as GMapping reads them).
    eprintln!(
        "intel bag: angle_min {} increment {}",
        first.angle_min_rad, first.angle_increment_rad
    );
    assert!((first.angle_min_rad + std::f64::consts::FRAC_PI_2).abs() < 1e-6);
    assert!(
        (first.angle_increment_rad - std::f64::consts::PI / 179.0).abs() < 1e-6,
        "{}",
        first.angle_increment_rad
    );
    let span_s = (stamps[stamps.len() - 1] - stamps[0]) as f64 * 1e-9;
    assert!((span_s - 2691.0).abs() < 5.0, "{span_s}");

    // The same data through the other reader: same scans (stamps within 1 µs: the bag holds
    // ROS time, the text log microseconds), same ranges, same beam geometry.
    let text = read_log(&clf, ReadOptions::default()).unwrap();
    assert_eq!(text.meta.num_scans, 13631);
    assert_eq!(text.meta.num_odometry, 26915);
    // The derived log is in stamp order, the bag in seq order: compare by original stamp.
    fn by_stamp(
        l: &meshslam_sim::dataset::SensorLog,
    ) -> Vec<(u64, &meshslam_slam::LaserScanInput)> {
        let mut v: Vec<_> = l.scan_stamps_ns.iter().copied().zip(l.scans()).collect();
        v.sort_by_key(|(s, _)| *s);
        v
    }
    for ((sa, a), (sb, b)) in by_stamp(&log).into_iter().zip(by_stamp(&text)) {
        assert!(sa.abs_diff(sb) <= 1000, "{sa} vs {sb}");
        assert_eq!(a.ranges_m.len(), b.ranges_m.len());
        for (ra, rb) in a.ranges_m.iter().zip(&b.ranges_m) {
            assert!((ra - rb).abs() <= 0.006, "{ra} vs {rb}");
        }
        assert!((a.angle_min_rad - b.angle_min_rad).abs() < 1e-6);
    }
}

fn odometry_score(log_rel: &str, relations_rel: &str) -> Option<(f64, usize, usize)> {
    let log_path = dataset_file("odometry_baseline", log_rel)?;
    let rel_path = dataset_file("odometry_baseline", relations_rel)?;
    let log = read_log(&log_path, ReadOptions::default()).unwrap();
    let odometry: Vec<OdometryInput> = log.odometry().copied().collect();
    // Interpolate at the (repaired) event stamps, score with the log's own stamps.
    let stamps = log.scan_stamps_ns.clone();
    let poses: Vec<_> = scan_stamps(&log)
        .iter()
        .map(|&s| interpolate_odometry(&odometry, s).unwrap())
        .collect();
    let relations = read_relations(&rel_path).unwrap();
    let rep = evaluate(
        Stamped {
            stamps_ns: &stamps,
            poses: &poses,
        },
        &relations,
        10_000_000,
    );
    Some((rep.translation_m.mean, rep.matched, rep.relations))
}

/// The README's figures for raw odometry (1.68 m on mit-csail, 7.4 m on intel): readers,
/// stamp matching and metric together reproduce them.
#[test]
fn raw_odometry_scores_as_the_readme_says() {
    if let Some((mean, matched, total)) =
        odometry_score("mit-csail/mit-csail.clf", "mit-csail/mit-csail.relations")
    {
        assert_eq!(matched, total);
        assert!((mean - 1.68).abs() < 0.01, "mit-csail odometry {mean}");
    }
    if let Some((mean, matched, total)) =
        odometry_score("intel/intel.orig.bag", "intel/intel.relations")
    {
        assert_eq!(matched, total);
        assert!((mean - 7.4).abs() < 0.05, "intel odometry {mean}");
    }
}

/// A bag cut short (a recording killed) and bags with damaged bytes give errors naming the
/// file, never a panic; in skip mode damaged messages are counted.
#[test]
fn damaged_intel_bag_gives_errors_not_panics() {
    let Some(bag) = dataset_file("damaged_bag", "intel/intel.orig.bag") else {
        return;
    };
    let bytes = std::fs::read(&bag).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cut.bag");
    for cut in [5usize, 13, 40, 100, 4096, 200_000, bytes.len() - 20_000] {
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let e = read_log(&p, ReadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("cut.bag"), "{e}");
    }
    // Flip bytes at spread positions inside the chunk section.
    let p = dir.path().join("flipped.bag");
    let mut failures = 0;
    for k in 1..7usize {
        let mut damaged = bytes.clone();
        let at = 4200 + k * 331_117 % (bytes.len() - 30_000);
        for b in &mut damaged[at..at + 8] {
            *b ^= 0x5a;
        }
        std::fs::write(&p, &damaged).unwrap();
        match read_log(&p, ReadOptions::default()) {
            Ok(log) => assert!(log.meta.num_scans <= 13631),
            Err(e) => {
                failures += 1;
                assert!(e.to_string().contains("flipped.bag"), "{e}");
            }
        }
        if let Ok(log) = read_log(
            &p,
            ReadOptions {
                skip_malformed: true,
                ..ReadOptions::default()
            },
        ) {
            assert!(log.meta.num_scans <= 13631);
        }
    }
    eprintln!(
        "damaged bags: {failures} of 6 rejected, the rest decoded (damage inside float payloads)"
    );
}
