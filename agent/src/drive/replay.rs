//! Replay of a recorded drive from a CARMEN text log (optionally gzip-compressed, `.gz`).
//!
//! Only the two record types a planar-laser robot needs are read; every other line
//! (`PARAM`, `SYNC`, `ROBOTLASER1`, comments starting with `#`, blank lines) is skipped:
//!
//! ```text
//! ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
//! FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp
//! ```
//!
//! Units are metres, radians, m/s, rad/s and seconds. A `FLASER` scan spans 180° from -90°
//! in `n` beams. Odometry comes from `ODOM` lines, or from the `FLASER` odometry fields when
//! the log has none (e.g. the MIT CSAIL log). Records are released in log order, each at
//! `start + (ipc_timestamp - first ipc_timestamp)` of the agent's clock (never earlier than
//! the one before it: some logs' stamps are not monotonic). The full dataset readers live in
//! `meshslam-sim`; this one stays minimal so the agent has no dependency on them.

use std::f64::consts::{FRAC_PI_2, PI};
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use meshslam_slam::pose::Pose2;
use meshslam_slam::sensor::{GyroInput, LaserScanInput, OdometryInput};

use super::{DriveError, Motion, OdometrySample, SensorDriver};

/// One parsed log record.
#[derive(Debug, Clone, PartialEq)]
enum Record {
    Odom {
        stamp_s: f64,
        pose: Pose2,
        v_mps: f64,
        omega_radps: f64,
    },
    Laser {
        stamp_s: f64,
        ranges_m: Vec<f32>,
        odom_pose: Pose2,
    },
}

impl Record {
    fn stamp_s(&self) -> f64 {
        match self {
            Record::Odom { stamp_s, .. } | Record::Laser { stamp_s, .. } => *stamp_s,
        }
    }
}

/// See the module docs.
pub struct ReplayDrive {
    path: PathBuf,
    lines: std::io::Lines<BufReader<Box<dyn Read + Send>>>,
    line_no: usize,
    range_max_m: f64,
    /// Log time of the first record and agent time of the first step.
    origin: Option<(f64, u64)>,
    last_due_ns: u64,
    next: Option<Record>,
    eof: bool,
    has_odom_lines: bool,
    odometry: Option<OdometrySample>,
    pending_scan: Option<LaserScanInput>,
    /// Scans replaced by a newer one before anybody took them.
    pub scans_skipped: u64,
}

impl std::fmt::Debug for ReplayDrive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReplayDrive")
            .field("path", &self.path)
            .field("line_no", &self.line_no)
            .field("eof", &self.eof)
            .finish_non_exhaustive()
    }
}

impl ReplayDrive {
    /// Opens `path` and reads up to its first record (so a wrong file fails at start-up).
    /// Ranges at or beyond `range_max_m` are "no return".
    pub fn open(path: &Path, range_max_m: f64) -> Result<Self, DriveError> {
        let io = |source| DriveError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let reader: Box<dyn Read + Send> = if path.extension().is_some_and(|e| e == "gz") {
            Box::new(flate2::read::MultiGzDecoder::new(file))
        } else {
            Box::new(file)
        };
        let mut drive = Self {
            path: path.to_path_buf(),
            lines: BufReader::new(reader).lines(),
            line_no: 0,
            range_max_m,
            origin: None,
            last_due_ns: 0,
            next: None,
            eof: false,
            has_odom_lines: false,
            odometry: None,
            pending_scan: None,
            scans_skipped: 0,
        };
        drive.next = drive.read_record()?;
        if drive.next.is_none() {
            return Err(DriveError::Format {
                path: drive.path.clone(),
                line: drive.line_no,
                reason: "no ODOM or FLASER record in the file".to_owned(),
            });
        }
        Ok(drive)
    }

    fn format_error(&self, reason: impl Into<String>) -> DriveError {
        DriveError::Format {
            path: self.path.clone(),
            line: self.line_no,
            reason: reason.into(),
        }
    }

    /// The next ODOM or FLASER record, or `None` at the end of the file.
    fn read_record(&mut self) -> Result<Option<Record>, DriveError> {
        loop {
            let Some(line) = self.lines.next() else {
                self.eof = true;
                return Ok(None);
            };
            self.line_no += 1;
            let line = line.map_err(|source| DriveError::Io {
                path: self.path.clone(),
                source,
            })?;
            let mut fields = line.split_whitespace();
            match fields.next() {
                Some("ODOM") => {
                    let f: Vec<&str> = fields.collect();
                    return self.parse_odom(&f).map(Some);
                }
                Some("FLASER") => {
                    let f: Vec<&str> = fields.collect();
                    return self.parse_flaser(&f).map(Some);
                }
                _ => {}
            }
        }
    }

    fn number(&self, fields: &[&str], i: usize, what: &str) -> Result<f64, DriveError> {
        let text = fields
            .get(i)
            .ok_or_else(|| self.format_error(format!("missing field {what}")))?;
        let value: f64 = text
            .parse()
            .map_err(|_| self.format_error(format!("{what}: {text:?} is not a number")))?;
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.format_error(format!("{what}: {text:?} is not finite")))
        }
    }

    fn parse_odom(&mut self, f: &[&str]) -> Result<Record, DriveError> {
        self.has_odom_lines = true;
        Ok(Record::Odom {
            pose: Pose2::new(
                self.number(f, 0, "x")?,
                self.number(f, 1, "y")?,
                self.number(f, 2, "theta")?,
            ),
            v_mps: self.number(f, 3, "tv")?,
            omega_radps: self.number(f, 4, "rv")?,
            stamp_s: self.number(f, 6, "ipc_timestamp")?,
        })
    }

    fn parse_flaser(&self, f: &[&str]) -> Result<Record, DriveError> {
        let n_f = self.number(f, 0, "num_readings")?;
        if !(2.0..=4096.0).contains(&n_f) || n_f.fract() != 0.0 {
            return Err(self.format_error(format!("num_readings {n_f} is not in 2 ..= 4096")));
        }
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let n = n_f as usize;
        let mut ranges_m = Vec::with_capacity(n);
        for i in 0..n {
            #[allow(clippy::cast_possible_truncation)]
            ranges_m.push(self.number(f, 1 + i, "range")? as f32);
        }
        let odom_pose = Pose2::new(
            self.number(f, n + 4, "odom_x")?,
            self.number(f, n + 5, "odom_y")?,
            self.number(f, n + 6, "odom_theta")?,
        );
        Ok(Record::Laser {
            stamp_s: self.number(f, n + 7, "ipc_timestamp")?,
            ranges_m,
            odom_pose,
        })
    }

    fn due_ns(&mut self, record: &Record, now_ns: u64) -> u64 {
        let (log_t0, agent_t0) = *self.origin.get_or_insert((record.stamp_s(), now_ns));
        let offset_s = (record.stamp_s() - log_t0).max(0.0);
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let due = agent_t0.saturating_add((offset_s * 1e9) as u64);
        due.max(self.last_due_ns)
    }

    fn apply(&mut self, record: Record, stamp_ns: u64) {
        match record {
            Record::Odom {
                pose,
                v_mps,
                omega_radps,
                ..
            } => self.set_odometry(pose, stamp_ns, Some((v_mps, omega_radps))),
            Record::Laser {
                ranges_m,
                odom_pose,
                ..
            } => {
                if !self.has_odom_lines {
                    self.set_odometry(odom_pose, stamp_ns, None);
                }
                #[allow(clippy::cast_precision_loss)]
                let angle_increment_rad = PI / (ranges_m.len() - 1) as f64;
                if self.pending_scan.is_some() {
                    self.scans_skipped += 1;
                }
                self.pending_scan = Some(LaserScanInput {
                    stamp_ns,
                    angle_min_rad: -FRAC_PI_2,
                    angle_increment_rad,
                    range_max_m: self.range_max_m,
                    ranges_m,
                    robot_from_laser: Pose2::new(0.0, 0.0, 0.0),
                });
            }
        }
    }

    fn set_odometry(&mut self, pose: Pose2, stamp_ns: u64, twist: Option<(f64, f64)>) {
        let (v_mps, omega_radps) = twist.unwrap_or_else(|| match self.odometry {
            Some(prev) if stamp_ns > prev.odometry.stamp_ns => {
                #[allow(clippy::cast_precision_loss)]
                let dt_s = (stamp_ns - prev.odometry.stamp_ns) as f64 * 1e-9;
                let d = prev.odometry.odom_from_robot.between(&pose);
                (d.x_m / dt_s, d.theta_rad / dt_s)
            }
            _ => (0.0, 0.0),
        });
        self.odometry = Some(OdometrySample {
            odometry: OdometryInput {
                stamp_ns,
                odom_from_robot: pose,
            },
            v_mps,
            omega_radps,
        });
    }
}

impl SensorDriver for ReplayDrive {
    fn name(&self) -> &'static str {
        "replay"
    }

    fn steerable(&self) -> bool {
        false
    }

    fn step(&mut self, now_ns: u64, _motion: Motion) -> Result<(), DriveError> {
        while let Some(record) = self.next.take() {
            let due = self.due_ns(&record, now_ns);
            if due > now_ns {
                self.next = Some(record);
                break;
            }
            self.last_due_ns = due;
            self.apply(record, due);
            // A malformed line is reported once; the reader has moved past it.
            self.next = self.read_record()?;
        }
        Ok(())
    }

    fn odometry(&self) -> Option<OdometrySample> {
        self.odometry
    }

    fn gyro(&self) -> Option<GyroInput> {
        None
    }

    fn take_scan(&mut self) -> Result<Option<LaserScanInput>, DriveError> {
        Ok(self.pending_scan.take())
    }

    fn finished(&self) -> bool {
        self.eof && self.next.is_none()
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use super::*;

    fn log(text: &str) -> tempfile::NamedTempFile {
        let mut file = tempfile::NamedTempFile::new().unwrap();
        file.write_all(text.as_bytes()).unwrap();
        file
    }

    #[test]
    fn releases_records_at_their_log_times() {
        let file = log(concat!(
            "# comment\nPARAM robot_width 0.5\n",
            "ODOM 1.0 2.0 0.5 0.3 0.1 0 100.0 host 100.0\n",
            "FLASER 3 1.0 2.0 81.9 1.0 2.0 0.5 1.0 2.0 0.5 100.1 host 100.1\n",
            "ODOM 1.1 2.0 0.5 0.3 0.1 0 100.5 host 100.5\n",
        ));
        let mut d = ReplayDrive::open(file.path(), 80.0).unwrap();
        d.step(1_000, Motion::Autonomous).unwrap();
        let odo = d.odometry().unwrap();
        assert_eq!(odo.odometry.stamp_ns, 1_000);
        assert_eq!(odo.v_mps, 0.3);
        assert!(d.take_scan().unwrap().is_none());
        d.step(1_000 + 100_000_000, Motion::Stop).unwrap();
        let scan = d.take_scan().unwrap().unwrap();
        assert_eq!(scan.ranges_m, vec![1.0, 2.0, 81.9]);
        assert_eq!(scan.range_max_m, 80.0);
        assert!((scan.angle_increment_rad - FRAC_PI_2).abs() < 1e-12);
        assert!(!d.finished());
        d.step(2_000_000_000, Motion::Stop).unwrap();
        assert!((d.odometry().unwrap().odometry.odom_from_robot.x_m - 1.1).abs() < 1e-12);
        assert!(d.finished());
    }

    #[test]
    fn flaser_odometry_is_used_without_odom_lines() {
        let file = log(concat!(
            "FLASER 2 1.0 2.0 0 0 0 0.0 0.0 0.0 10.0 h 10.0\n",
            "FLASER 2 1.0 2.0 0 0 0 0.5 0.0 0.0 11.0 h 11.0\n",
        ));
        let mut d = ReplayDrive::open(file.path(), 80.0).unwrap();
        d.step(0, Motion::Autonomous).unwrap();
        d.step(1_000_000_000, Motion::Autonomous).unwrap();
        let odo = d.odometry().unwrap();
        assert!((odo.v_mps - 0.5).abs() < 1e-9, "{odo:?}");
        assert_eq!(d.scans_skipped, 1);
    }

    #[test]
    fn malformed_line_names_file_and_line() {
        let file = log("ODOM 1 2 3 0 0 0 5 h 5\nFLASER 3 1.0 x 3.0 0 0 0 0 0 0 6 h 6\n");
        let mut d = ReplayDrive::open(file.path(), 80.0).unwrap();
        let err = d
            .step(10_000_000_000, Motion::Stop)
            .unwrap_err()
            .to_string();
        assert!(err.contains(":2:"), "{err}");
        assert!(err.contains("range"), "{err}");
    }

    #[test]
    fn empty_or_missing_file_fails_at_open() {
        let file = log("PARAM x 1\n");
        let err = ReplayDrive::open(file.path(), 80.0)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no ODOM or FLASER"), "{err}");
        let err = ReplayDrive::open(Path::new("/nonexistent/x.log"), 80.0)
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/x.log"), "{err}");
    }
}
