//! CARMEN reader on logs the tests write.

use std::io::Write;
use std::path::Path;

use meshslam_sim::dataset::{DatasetError, EventOrder, ReadOptions, SensorEvent, carmen, read_log};

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn flaser(n: usize, range: f32, odom: (f64, f64, f64), stamp: &str) -> String {
    let ranges: Vec<String> = (0..n).map(|_| format!("{range}")).collect();
    format!(
        "FLASER {n} {} 9.0 9.0 0.5 {} {} {} {stamp} host 0.123\n",
        ranges.join(" "),
        odom.0,
        odom.1,
        odom.2
    )
}

#[test]
fn flaser_only_log_gives_scan_odometry_with_repaired_stamps() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("# comment\nPARAM robot_frontlaser_offset 0.2 1.0 host 1.0\n");
    text += &flaser(361, 81.91, (0.0, 0.0, 0.0), "100.000001");
    // Stamped too late for its place in the log: the line order is the truth.
    text += &flaser(361, 2.0, (1.0, 2.0, 0.1), "100.900000");
    text += &flaser(361, 2.0, (2.0, 2.0, 0.1), "100.400001");
    text += "SYNC 1 2 3\n\n";
    let p = write(dir.path(), "a.clf", &text);
    // Stamp order (default): merged by the stamps as written.
    let by_stamp = read_log(&p, ReadOptions::default()).unwrap();
    assert_eq!(by_stamp.meta.out_of_order_stamps, 2);
    assert_eq!(by_stamp.meta.repaired_stamps, 0);
    assert_eq!(
        by_stamp.scan_stamps_ns,
        vec![100_000_001_000, 100_400_001_000, 100_900_000_000]
    );
    // Record order: the line order is kept and the late stamp repaired.
    let options = ReadOptions {
        order: EventOrder::Record,
        ..ReadOptions::default()
    };
    let log = read_log(&p, options).unwrap();
    assert_eq!(log.meta.num_scans, 3);
    assert_eq!(log.meta.num_odometry, 3);
    assert_eq!(
        log.meta.ignored_records, 1,
        "PARAM offset is used, SYNC ignored: {:?}",
        log.meta
    );
    assert_eq!(
        log.meta.out_of_order_stamps, 2,
        "one step back in the scans and in their odometry"
    );
    assert_eq!(log.meta.repaired_stamps, 2);
    assert_eq!(log.meta.robot_from_laser.x_m, 0.2);
    assert_eq!(
        log.scan_stamps_ns,
        vec![100_000_001_000, 100_900_000_000, 100_400_001_000]
    );
    let stamps: Vec<u64> = log.events.iter().map(SensorEvent::stamp_ns).collect();
    let mid = 100_000_001_000 + (100_400_001_000 - 100_000_001_000) / 2;
    assert_eq!(
        stamps,
        vec![
            100_000_001_000,
            100_000_001_000,
            mid,
            mid,
            100_400_001_000,
            100_400_001_000
        ]
    );
    // Odometry precedes the scan with the same stamp, comes from the odom fields, and the
    // log's order is kept.
    let SensorEvent::Odometry(o) = &log.events[2] else {
        panic!("{:?}", log.events[2])
    };
    assert_eq!((o.odom_from_robot.x_m, o.odom_from_robot.y_m), (1.0, 2.0));
    let SensorEvent::Laser(l) = &log.events[3] else {
        panic!()
    };
    assert_eq!(l.ranges_m.len(), 361);
    assert!((l.angle_min_rad + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert!((l.angle_increment_rad - 0.5f64.to_radians()).abs() < 1e-12);
    assert_eq!(l.robot_from_laser.x_m, 0.2);
    // 81.91 is the SICK no-return code: at or beyond range_max.
    let SensorEvent::Laser(l0) = &log.events[1] else {
        panic!()
    };
    assert!(f64::from(l0.ranges_m[0]) >= l0.range_max_m);
    assert!(f64::from(l.ranges_m[0]) < l.range_max_m);
}

#[test]
fn odom_lines_win_over_scan_pose_fields_and_180_beams_are_one_degree() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::new();
    text += "ODOM 0.0 0.0 0.0 0.1 0.0 0.0 10.0 host 10.0\n";
    text += &flaser(180, 1.0, (5.0, 5.0, 5.0), "10.5");
    text += "ODOM 1.0 0.0 0.0 0.1 0.0 0.0 11.0 host 11.0\n";
    let p = write(dir.path(), "b.log", &text);
    let log = read_log(&p, ReadOptions::default()).unwrap();
    assert_eq!(log.meta.num_odometry, 2, "only the ODOM lines");
    let scan = log.scans().next().unwrap();
    assert!((scan.angle_increment_rad - 1f64.to_radians()).abs() < 1e-12);
    assert_eq!(scan.ranges_m.len(), 180);
}

#[test]
fn robotlaser1_gives_mounting_and_gzip_is_detected() {
    let dir = tempfile::tempdir().unwrap();
    let ranges = ["3.0"; 5].join(" ");
    // laser pose 0.1 m ahead of the robot, robot at (1, 0) facing +y.
    let line = format!(
        "ROBOTLASER1 0 -0.5 1.0 0.25 50.0 0.01 0 5 {ranges} 0 1.0 0.1 1.5707963267948966 1.0 0.0 1.5707963267948966 0 0 0 0 0 42.0 host 42.0\n"
    );
    let p = dir.path().join("c.log.gz");
    let mut gz = flate2::write::GzEncoder::new(
        std::fs::File::create(&p).unwrap(),
        flate2::Compression::fast(),
    );
    gz.write_all(line.as_bytes()).unwrap();
    gz.finish().unwrap();
    let log = read_log(&p, ReadOptions::default()).unwrap();
    let scan = log.scans().next().unwrap();
    assert_eq!(scan.stamp_ns, 42_000_000_000);
    assert!(
        (scan.robot_from_laser.x_m - 0.1).abs() < 1e-9,
        "{:?}",
        scan.robot_from_laser
    );
    assert!(scan.robot_from_laser.y_m.abs() < 1e-9);
    assert_eq!(scan.angle_min_rad, -0.5);
    assert_eq!(scan.angle_increment_rad, 0.25);
    assert_eq!(scan.range_max_m, 50.0);
    assert_eq!(log.meta.num_odometry, 1);
}

#[test]
fn malformed_lines_name_file_and_line_or_are_counted() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = flaser(3, 1.0, (0.0, 0.0, 0.0), "1.0");
    text += "FLASER 3 1.0 1.0 0 0 0 0 0 0 2.0 host 2.0\n"; // one range missing
    text += "ODOM 0 0 zero 0 0 0 3.0 host 3.0\n"; // bad number
    text += "FLASER 3 1 1 1 0 0 0 0 0 0 -4.0 host 4\n"; // bad stamp
    text += &flaser(3, 1.0, (0.0, 0.0, 0.0), "5.0");
    let p = write(dir.path(), "bad.clf", &text);

    let err = read_log(&p, ReadOptions::default()).unwrap_err();
    let DatasetError::Line { line, ref what, .. } = err else {
        panic!("{err}")
    };
    assert_eq!(line, 2);
    assert!(what.contains("expected 14"), "{what}");
    let msg = err.to_string();
    assert!(msg.contains("bad.clf:2:"), "{msg}");

    let log = read_log(
        &p,
        ReadOptions {
            skip_malformed: true,
            ..ReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(log.meta.num_scans, 2);
    assert_eq!(log.meta.skipped_count, 3);
    let where_: Vec<&str> = log
        .meta
        .skipped_examples
        .iter()
        .map(|s| s.location.as_str())
        .collect();
    assert_eq!(where_, vec!["line 2", "line 3", "line 4"]);
    assert!(
        log.meta.skipped_examples[1].reason.contains("theta"),
        "{:?}",
        log.meta.skipped_examples[1]
    );
    assert!(
        log.meta.skipped_examples[2]
            .reason
            .contains("ipc_timestamp")
    );
}

#[test]
fn truncated_and_binary_input_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let full = flaser(10, 1.0, (0.0, 0.0, 0.0), "1.0");
    for cut in 1..full.len() - 1 {
        let text = &full[..cut];
        let p = write(dir.path(), "t.clf", text);
        // Either a clean error naming line 1, or (for cuts inside the last token) a parse.
        if let Err(e) = carmen::read_carmen(&p, ReadOptions::default()) {
            assert!(e.to_string().contains("t.clf:1:"), "{e}");
        }
    }
    let p = dir.path().join("bin.clf");
    std::fs::write(&p, [b'F', 0xff, 0xfe, b'\n']).unwrap();
    let e = read_log(&p, ReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("not UTF-8"), "{e}");
    let e = read_log(&dir.path().join("missing.clf"), ReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("missing.clf"), "{e}");
}
