//! CARMEN text logs (plain or gzip): `FLASER`, `ROBOTLASER1`, `RAWLASER1..4`, `ODOM` and the
//! `robot_frontlaser_offset` parameter. Other messages are counted as ignored.
//!
//! Line formats (whitespace-separated, from CARMEN's logger):
//! - `FLASER n r_1..r_n x y theta odom_x odom_y odom_theta ipc_stamp host logger_stamp`.
//!   In raw logs `x y theta` is odometry too; only the `odom_*` fields are used, and only as
//!   odometry (never as a result). Beams span 180° from -90°: 1° apart for 180 readings,
//!   `180°/(n-1)` for odd counts (181, 361), `180°/n` otherwise.
//! - `ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1..r_n
//!   m e_1..e_m laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety
//!   side_safety turn_axis ipc_stamp host logger_stamp`: the robot pose is odometry; the
//!   laser mounting is `robot⁻¹ · laser`.
//! - `RAWLASERk type start_angle fov resolution max_range accuracy remission_mode n r_1..r_n
//!   m e_1..e_m ipc_stamp host logger_stamp` (no pose; mounting from the parameter).
//! - `ODOM x y theta tv rv accel ipc_stamp host logger_stamp`.
//! - `PARAM robot_frontlaser_offset <m forward> ...`.
//!
//! Stamps are the ipc time stamps (absolute Unix seconds; the relations files use them).
//! When a log has `ODOM` lines, they are the odometry and the scans' pose fields are not
//! used; otherwise each scan's odometry fields give one odometry reading at its stamp.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use meshslam_slam::{LaserScanInput, OdometryInput, Pose2};

use super::log::{LogFormat, LogMeta, SensorLog, assemble};
use super::{DatasetError, ReadOptions, parse_stamp_ns};

/// The SICK scanners in these logs report "no return" as 81.83 m or 81.91 m; readings at or
/// beyond this are no return (free space up to the insertion limit, never an obstacle).
pub const SICK_NO_RETURN_M: f64 = 81.8;

/// Reads a CARMEN log from a file (gzip is detected by its magic bytes).
///
/// # Errors
/// I/O errors, and malformed lines (file and line named) unless `skip_malformed`.
pub fn read_carmen(path: &Path, options: ReadOptions) -> Result<SensorLog, DatasetError> {
    let io_err = |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io_err)?;
    let mut magic = [0u8; 2];
    let gz = file.read_exact(&mut magic).is_ok() && magic == [0x1f, 0x8b];
    let file = std::fs::File::open(path).map_err(io_err)?;
    let reader: Box<dyn BufRead> = if gz {
        Box::new(BufReader::new(flate2::read::MultiGzDecoder::new(file)))
    } else {
        Box::new(BufReader::new(file))
    };
    parse_carmen(reader, path, options)
}

/// One parsed line.
enum Line {
    Scan {
        scan: LaserScanInput,
        odom_from_robot: Option<Pose2>,
        mount_in_line: bool,
    },
    Odom(OdometryInput),
    FrontLaserOffset(f64),
    Ignored,
    Blank,
}

/// Parses CARMEN text from any reader; `path` is used in messages only.
///
/// # Errors
/// See [`read_carmen`].
pub fn parse_carmen(
    mut reader: impl BufRead,
    path: &Path,
    options: ReadOptions,
) -> Result<SensorLog, DatasetError> {
    let mut meta = LogMeta::new(path.to_owned(), LogFormat::Carmen);
    let mut scans: Vec<(LaserScanInput, Option<Pose2>, bool)> = Vec::new();
    let mut odoms: Vec<OdometryInput> = Vec::new();
    let mut front_laser_offset_m: Option<f64> = None;
    let mut buf = Vec::new();
    let mut line_no = 0usize;
    loop {
        buf.clear();
        let n = reader
            .read_until(b'\n', &mut buf)
            .map_err(|source| DatasetError::Io {
                path: path.to_owned(),
                source,
            })?;
        if n == 0 {
            break;
        }
        line_no += 1;
        let parsed = std::str::from_utf8(&buf)
            .map_err(|_| "not UTF-8 text".to_owned())
            .and_then(parse_line);
        match parsed {
            Ok(Line::Scan {
                scan,
                odom_from_robot,
                mount_in_line,
            }) => {
                scans.push((scan, odom_from_robot, mount_in_line));
            }
            Ok(Line::Odom(o)) => odoms.push(o),
            Ok(Line::FrontLaserOffset(v)) => front_laser_offset_m = Some(v),
            Ok(Line::Ignored) => meta.ignored_records += 1,
            Ok(Line::Blank) => {}
            Err(what) => {
                if options.skip_malformed {
                    meta.record_skip(format!("line {line_no}"), what);
                } else {
                    return Err(DatasetError::Line {
                        path: path.to_owned(),
                        line: line_no,
                        what,
                    });
                }
            }
        }
    }

    let offset_mount = front_laser_offset_m.map(|fwd| Pose2::new(fwd, 0.0, 0.0));
    if let Some(fwd) = front_laser_offset_m {
        meta.laser_offset_source = format!("PARAM robot_frontlaser_offset {fwd} m");
        meta.robot_from_laser = Pose2::new(fwd, 0.0, 0.0);
    }
    let use_scan_odometry = odoms.is_empty();
    let mut scan_inputs = Vec::with_capacity(scans.len());
    for (mut scan, odom, mount_in_line) in scans {
        if mount_in_line {
            meta.robot_from_laser = scan.robot_from_laser;
            meta.laser_offset_source = "ROBOTLASER1 laser and robot poses".to_owned();
        } else if let Some(m) = offset_mount {
            scan.robot_from_laser = m;
        }
        if use_scan_odometry && let Some(odom_from_robot) = odom {
            odoms.push(OdometryInput {
                stamp_ns: scan.stamp_ns,
                odom_from_robot,
            });
        }
        scan_inputs.push(scan);
    }
    Ok(assemble(odoms, scan_inputs, meta, options.order))
}

fn parse_line(text: &str) -> Result<Line, String> {
    let text = text.trim();
    if text.is_empty() || text.starts_with('#') {
        return Ok(Line::Blank);
    }
    let tokens: Vec<&str> = text.split_ascii_whitespace().collect();
    match tokens[0] {
        "FLASER" => parse_flaser(&tokens),
        "ROBOTLASER1" => parse_robotlaser(&tokens),
        "RAWLASER1" | "RAWLASER2" | "RAWLASER3" | "RAWLASER4" => {
            // Only the front laser (RAWLASER1) feeds SLAM; the others are counted as ignored.
            if tokens[0] == "RAWLASER1" {
                parse_rawlaser(&tokens)
            } else {
                Ok(Line::Ignored)
            }
        }
        "ODOM" => parse_odom(&tokens),
        "PARAM" => {
            if tokens.get(1) == Some(&"robot_frontlaser_offset") {
                let v = number(&tokens, 2, "robot_frontlaser_offset")?;
                Ok(Line::FrontLaserOffset(v))
            } else {
                Ok(Line::Ignored)
            }
        }
        _ => Ok(Line::Ignored),
    }
}

fn number(tokens: &[&str], i: usize, what: &str) -> Result<f64, String> {
    let t = tokens
        .get(i)
        .ok_or_else(|| format!("{}: line ends before field {i} ({what})", tokens[0]))?;
    let v: f64 = t
        .parse()
        .map_err(|_| format!("{}: field {i} ({what}) is not a number: {t:?}", tokens[0]))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!(
            "{}: field {i} ({what}) is not finite: {t:?}",
            tokens[0]
        ))
    }
}

fn count_field(tokens: &[&str], i: usize, what: &str) -> Result<usize, String> {
    let t = tokens
        .get(i)
        .ok_or_else(|| format!("{}: line ends before field {i} ({what})", tokens[0]))?;
    let n: usize = t
        .parse()
        .map_err(|_| format!("{}: field {i} ({what}) is not a count: {t:?}", tokens[0]))?;
    // A guard against absurd counts: a real scanner has at most a few thousand beams.
    if n > 100_000 {
        return Err(format!(
            "{}: field {i} ({what}) = {n} is implausible",
            tokens[0]
        ));
    }
    Ok(n)
}

fn stamp(tokens: &[&str], i: usize) -> Result<u64, String> {
    let t = tokens
        .get(i)
        .ok_or_else(|| format!("{}: line ends before field {i} (ipc_timestamp)", tokens[0]))?;
    parse_stamp_ns(t).ok_or_else(|| {
        format!(
            "{}: field {i} (ipc_timestamp) is not a non-negative decimal: {t:?}",
            tokens[0]
        )
    })
}

fn expect_len(tokens: &[&str], len: usize, layout: &str) -> Result<(), String> {
    if tokens.len() == len {
        Ok(())
    } else {
        Err(format!(
            "{}: {} fields, expected {len} ({layout})",
            tokens[0],
            tokens.len()
        ))
    }
}

fn ranges(tokens: &[&str], first: usize, n: usize) -> Result<Vec<f32>, String> {
    (first..first + n)
        .map(|i| {
            let v = number(tokens, i, "range")?;
            Ok(v as f32)
        })
        .collect()
}

fn parse_flaser(tokens: &[&str]) -> Result<Line, String> {
    let n = count_field(tokens, 1, "num_readings")?;
    expect_len(
        tokens,
        2 + n + 9,
        "FLASER n ranges x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp",
    )?;
    let r = ranges(tokens, 2, n)?;
    let p = 2 + n;
    let odom = Pose2::new(
        number(tokens, p + 3, "odom_x")?,
        number(tokens, p + 4, "odom_y")?,
        number(tokens, p + 5, "odom_theta")?,
    );
    let stamp_ns = stamp(tokens, p + 6)?;
    let fov = std::f64::consts::PI;
    let increment = if n % 2 == 1 {
        fov / (n.max(2) - 1) as f64
    } else {
        fov / n.max(1) as f64
    };
    Ok(Line::Scan {
        scan: LaserScanInput {
            stamp_ns,
            angle_min_rad: -fov / 2.0,
            angle_increment_rad: increment,
            range_max_m: SICK_NO_RETURN_M,
            ranges_m: r,
            robot_from_laser: Pose2::IDENTITY,
        },
        odom_from_robot: Some(odom),
        mount_in_line: false,
    })
}

/// Fields shared by ROBOTLASER1 and RAWLASERk up to the remissions; returns the scan (stamp
/// unset) and the index after the remissions.
fn parse_laser_config(tokens: &[&str]) -> Result<(LaserScanInput, usize), String> {
    let start_angle = number(tokens, 2, "start_angle")?;
    let _fov = number(tokens, 3, "fov")?;
    let resolution = number(tokens, 4, "angular_resolution")?;
    let max_range = number(tokens, 5, "maximum_range")?;
    let n = count_field(tokens, 8, "num_readings")?;
    let r = ranges(tokens, 9, n)?;
    let m = count_field(tokens, 9 + n, "num_remissions")?;
    let after = 10 + n + m;
    if tokens.len() < after {
        return Err(format!(
            "{}: line ends inside the {m} remissions",
            tokens[0]
        ));
    }
    let range_max_m = if max_range > 0.0 {
        max_range.min(SICK_NO_RETURN_M)
    } else {
        SICK_NO_RETURN_M
    };
    Ok((
        LaserScanInput {
            stamp_ns: 0,
            angle_min_rad: start_angle,
            angle_increment_rad: resolution,
            range_max_m,
            ranges_m: r,
            robot_from_laser: Pose2::IDENTITY,
        },
        after,
    ))
}

fn parse_robotlaser(tokens: &[&str]) -> Result<Line, String> {
    let (mut scan, p) = parse_laser_config(tokens)?;
    expect_len(
        tokens,
        p + 14,
        "ROBOTLASER1 ... remissions laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety side_safety turn_axis ipc_timestamp host logger_timestamp",
    )?;
    let laser = Pose2::new(
        number(tokens, p, "laser_pose_x")?,
        number(tokens, p + 1, "laser_pose_y")?,
        number(tokens, p + 2, "laser_pose_theta")?,
    );
    let robot = Pose2::new(
        number(tokens, p + 3, "robot_pose_x")?,
        number(tokens, p + 4, "robot_pose_y")?,
        number(tokens, p + 5, "robot_pose_theta")?,
    );
    scan.stamp_ns = stamp(tokens, p + 11)?;
    scan.robot_from_laser = robot.between(&laser);
    Ok(Line::Scan {
        scan,
        odom_from_robot: Some(robot),
        mount_in_line: true,
    })
}

fn parse_rawlaser(tokens: &[&str]) -> Result<Line, String> {
    let (mut scan, p) = parse_laser_config(tokens)?;
    expect_len(
        tokens,
        p + 3,
        "RAWLASER1 ... remissions ipc_timestamp host logger_timestamp",
    )?;
    scan.stamp_ns = stamp(tokens, p)?;
    Ok(Line::Scan {
        scan,
        odom_from_robot: None,
        mount_in_line: false,
    })
}

fn parse_odom(tokens: &[&str]) -> Result<Line, String> {
    expect_len(
        tokens,
        10,
        "ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp",
    )?;
    let odom_from_robot = Pose2::new(
        number(tokens, 1, "x")?,
        number(tokens, 2, "y")?,
        number(tokens, 3, "theta")?,
    );
    Ok(Line::Odom(OdometryInput {
        stamp_ns: stamp(tokens, 7)?,
        odom_from_robot,
    }))
}
