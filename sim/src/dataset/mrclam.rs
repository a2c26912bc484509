//! Reader for the UTIAS MR.CLAM multi-robot dataset (Leung et al., IJRR 2011).
//!
//! Files of one run (`MRCLAM_DatasetN/`), whitespace-separated, `#` starts a comment line:
//! - `RobotN_Odometry.dat`: time [s], forward velocity [m/s], angular velocity [rad/s]
//! - `RobotN_Measurement.dat`: time [s], barcode, range [m], bearing [rad]
//! - `RobotN_Groundtruth.dat`: time [s], x [m], y [m], θ [rad] (motion capture)
//! - `Landmark_Groundtruth.dat`: subject, x [m], y [m], σx [m], σy [m]
//! - `Barcodes.dat`: subject, barcode
//!
//! Subjects 1-5 are the robots, 6-20 the landmarks. Note that the measurement files carry
//! *barcodes*, not subject numbers: [`MrclamDataset::subject_of_barcode`] maps them.
//! Stamps are on one absolute clock for all robots; records are sorted by time (stable) if a
//! file is not.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use meshslam_slam::Pose2;

use super::{DatasetError, parse_stamp_ns};

/// Number of robots in every MR.CLAM run; subjects `1..=NUM_ROBOTS` are robots.
pub const NUM_ROBOTS: u32 = 5;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityRecord {
    pub stamp_ns: u64,
    pub v_mps: f64,
    pub omega_radps: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasurementRecord {
    pub stamp_ns: u64,
    pub barcode: u32,
    pub range_m: f64,
    pub bearing_rad: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRecord {
    pub stamp_ns: u64,
    pub world_from_robot: Pose2,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkTruth {
    pub subject: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub sigma_x_m: f64,
    pub sigma_y_m: f64,
}

/// What a barcode in a measurement file denotes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Subject {
    Robot(u32),
    Landmark(u32),
}

/// One robot's three files.
#[derive(Debug, Clone, PartialEq)]
pub struct MrclamRobot {
    pub robot: u32,
    pub odometry: Vec<VelocityRecord>,
    pub measurements: Vec<MeasurementRecord>,
    pub groundtruth: Vec<PoseRecord>,
}

/// A run: shared files plus the requested robots.
#[derive(Debug, Clone, PartialEq)]
pub struct MrclamDataset {
    pub dir: PathBuf,
    /// Barcode -> subject number.
    pub subject_of_barcode: BTreeMap<u32, u32>,
    pub landmarks: Vec<LandmarkTruth>,
    pub robots: Vec<MrclamRobot>,
}

impl MrclamDataset {
    /// Classifies a barcode seen in a measurement file; `None` for an unknown barcode.
    #[must_use]
    pub fn subject(&self, barcode: u32) -> Option<Subject> {
        let subject = *self.subject_of_barcode.get(&barcode)?;
        Some(if (1..=NUM_ROBOTS).contains(&subject) {
            Subject::Robot(subject)
        } else {
            Subject::Landmark(subject)
        })
    }
}

/// Reads the shared files and robots `robots` (1-based) of the run in `dir`.
///
/// # Errors
/// A missing or unreadable file, or a malformed line (the error names file and line).
pub fn read_dataset(dir: &Path, robots: &[u32]) -> Result<MrclamDataset, DatasetError> {
    let barcodes = read_table(&dir.join("Barcodes.dat"), 2, |_, f| {
        Ok((parse_u32(f[0], "subject")?, parse_u32(f[1], "barcode")?))
    })?;
    let mut subject_of_barcode = BTreeMap::new();
    for (subject, barcode) in barcodes {
        subject_of_barcode.insert(barcode, subject);
    }
    let landmarks = read_table(&dir.join("Landmark_Groundtruth.dat"), 5, |_, f| {
        Ok(LandmarkTruth {
            subject: parse_u32(f[0], "subject")?,
            x_m: parse_f64(f[1], "x")?,
            y_m: parse_f64(f[2], "y")?,
            sigma_x_m: parse_f64(f[3], "x std-dev")?,
            sigma_y_m: parse_f64(f[4], "y std-dev")?,
        })
    })?;
    let robots = robots
        .iter()
        .map(|&n| read_robot(dir, n))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(MrclamDataset {
        dir: dir.to_owned(),
        subject_of_barcode,
        landmarks,
        robots,
    })
}

/// Reads `RobotN_{Odometry,Measurement,Groundtruth}.dat`.
///
/// # Errors
/// As [`read_dataset`].
pub fn read_robot(dir: &Path, robot: u32) -> Result<MrclamRobot, DatasetError> {
    let file = |kind: &str| dir.join(format!("Robot{robot}_{kind}.dat"));
    let mut odometry = read_table(&file("Odometry"), 3, |stamp_ns, f| {
        Ok(VelocityRecord {
            stamp_ns,
            v_mps: parse_f64(f[1], "forward velocity")?,
            omega_radps: parse_f64(f[2], "angular velocity")?,
        })
    })?;
    let mut measurements = read_table(&file("Measurement"), 4, |stamp_ns, f| {
        Ok(MeasurementRecord {
            stamp_ns,
            barcode: parse_u32(f[1], "barcode")?,
            range_m: parse_f64(f[2], "range")?,
            bearing_rad: parse_f64(f[3], "bearing")?,
        })
    })?;
    let mut groundtruth = read_table(&file("Groundtruth"), 4, |stamp_ns, f| {
        Ok(PoseRecord {
            stamp_ns,
            world_from_robot: Pose2::new(
                parse_f64(f[1], "x")?,
                parse_f64(f[2], "y")?,
                parse_f64(f[3], "orientation")?,
            ),
        })
    })?;
    odometry.sort_by_key(|r| r.stamp_ns);
    measurements.sort_by_key(|r| r.stamp_ns);
    groundtruth.sort_by_key(|r| r.stamp_ns);
    Ok(MrclamRobot {
        robot,
        odometry,
        measurements,
        groundtruth,
    })
}

fn parse_f64(text: &str, what: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{what}: `{text}` is not a finite number")),
    }
}

fn parse_u32(text: &str, what: &str) -> Result<u32, String> {
    text.parse::<u32>()
        .map_err(|_| format!("{what}: `{text}` is not a non-negative integer"))
}

/// Reads a whitespace table with exactly `columns` fields per data line. The closure gets
/// the first field parsed as a stamp (only meaningful for timed files) and the fields.
fn read_table<T>(
    path: &Path,
    columns: usize,
    parse: impl Fn(u64, &[&str]) -> Result<T, String>,
) -> Result<Vec<T>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut rows = Vec::new();
    for (index, line) in text.lines().enumerate() {
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = trimmed.split_whitespace().collect();
        let fail = |what: String| DatasetError::Line {
            path: path.to_owned(),
            line: index + 1,
            what,
        };
        if fields.len() != columns {
            return Err(fail(format!(
                "expected {columns} fields, found {}",
                fields.len()
            )));
        }
        // Timed files start with a decimal stamp; the untimed ones (barcodes, landmarks)
        // start with an integer subject, which also parses.
        let stamp_ns = parse_stamp_ns(fields[0]).ok_or_else(|| {
            fail(format!(
                "`{}` is not a non-negative decimal number",
                fields[0]
            ))
        })?;
        rows.push(parse(stamp_ns, &fields).map_err(fail)?);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, body: &str) {
        std::fs::write(dir.join(name), body).unwrap();
    }

    fn fixture(dir: &Path) {
        let header = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# format\n";
        write(
            dir,
            "Barcodes.dat",
            &format!("{header}  1 \t 5 \n  2 \t 14 \n  6 \t 63 \n"),
        );
        write(
            dir,
            "Landmark_Groundtruth.dat",
            &format!("{header}  6 \t 0.5 \t -4.25 \t 0.0001 \t 0.0002 \n"),
        );
        write(
            dir,
            "Robot1_Odometry.dat",
            &format!("{header}1248444187.156 \t 0.086 \t -0.398 \n1248444187.186 \t 0.0 \t 0.0\n"),
        );
        write(
            dir,
            "Robot1_Measurement.dat",
            &format!(
                "{header}1248444189.599 \t 14 \t 3.787 \t -0.257 \n1248444189.599 \t 63 \t 6.758 \t -0.005\n"
            ),
        );
        write(
            dir,
            "Robot1_Groundtruth.dat",
            &format!(
                "{header}1248444175.115 \t 1.5 \t -3.5 \t 2.25 \n1248444175.103 \t 1.0 \t -3.0 \t 2.0\n"
            ),
        );
    }

    #[test]
    fn reads_all_files_and_maps_barcodes() {
        let tmp = tempfile::tempdir().unwrap();
        fixture(tmp.path());
        let d = read_dataset(tmp.path(), &[1]).unwrap();
        assert_eq!(d.landmarks.len(), 1);
        assert_eq!(d.landmarks[0].subject, 6);
        assert!((d.landmarks[0].y_m + 4.25).abs() < 1e-12);
        let r = &d.robots[0];
        assert_eq!(r.odometry.len(), 2);
        assert_eq!(r.odometry[0].stamp_ns, 1_248_444_187_156_000_000);
        assert!((r.odometry[0].omega_radps + 0.398).abs() < 1e-12);
        assert_eq!(r.measurements[1].barcode, 63);
        assert_eq!(d.subject(14), Some(Subject::Robot(2)));
        assert_eq!(d.subject(63), Some(Subject::Landmark(6)));
        assert_eq!(d.subject(34), None);
        // Ground truth was out of order in the file: sorted.
        assert_eq!(r.groundtruth[0].stamp_ns, 1_248_444_175_103_000_000);
        assert!((r.groundtruth[1].world_from_robot.theta_rad - 2.25).abs() < 1e-12);
    }

    #[test]
    fn malformed_lines_name_file_and_line() {
        let tmp = tempfile::tempdir().unwrap();
        fixture(tmp.path());
        write(
            tmp.path(),
            "Robot1_Measurement.dat",
            "# c\n1.0 14 3.7 -0.2\n2.0 14 abc -0.2\n",
        );
        let err = read_robot(tmp.path(), 1).unwrap_err().to_string();
        assert!(
            err.contains("Robot1_Measurement.dat:3") && err.contains("range"),
            "{err}"
        );
        write(tmp.path(), "Robot1_Measurement.dat", "1.0 14 3.7\n");
        let err = read_robot(tmp.path(), 1).unwrap_err().to_string();
        assert!(
            err.contains("Robot1_Measurement.dat:1") && err.contains("expected 4 fields"),
            "{err}"
        );
        write(tmp.path(), "Robot1_Odometry.dat", "# c\n\n-5.0 0.1 0.0\n");
        let err = read_robot(tmp.path(), 1).unwrap_err().to_string();
        assert!(err.contains("Robot1_Odometry.dat:3"), "{err}");
        fixture(tmp.path());
        write(tmp.path(), "Robot1_Groundtruth.dat", "1.0 0.0 NaN 0.0\n");
        assert!(
            read_robot(tmp.path(), 1)
                .unwrap_err()
                .to_string()
                .contains("Robot1_Groundtruth.dat:1")
        );
        let err = read_robot(tmp.path(), 9).unwrap_err().to_string();
        assert!(err.contains("Robot9_Odometry.dat"), "{err}");
    }
}
