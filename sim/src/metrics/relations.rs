//! The relation metric of Kümmerle et al., "On measuring the accuracy of SLAM algorithms"
//! (Autonomous Robots 27(4), 2009), as the benchmark's README states it: for every
//! ground-truth relation `(t1, t2, x, y, z, roll, pitch, yaw)` (the pose at `t2` in the robot
//! frame at `t1`), take the estimated poses at `t1` and `t2`, form the same relative pose,
//! subtract component-wise from the ground truth (angle wrapped), and report mean and sample
//! standard deviation over all relations of `|(dx, dy)|` (m) and `|dθ|` (deg), and of the
//! squared variants (m², deg²).
//!
//! Relation stamps are matched to trajectory stamps exactly or to the nearest stamp within a
//! tolerance; unmatched relations are counted and left out (the report says how many).

use std::io::BufRead;
use std::path::{Path, PathBuf};

use meshslam_slam::{Pose2, normalize_angle};

use crate::dataset::parse_stamp_ns;

/// One ground-truth relation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relation {
    pub t1_ns: u64,
    pub t2_ns: u64,
    /// The pose at `t2` in the robot frame at `t1`.
    pub t1_from_t2: Pose2,
}

/// A bad relations file.
#[derive(Debug, thiserror::Error)]
pub enum RelationsError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {what}")]
    Line {
        path: PathBuf,
        line: usize,
        what: String,
    },
}

/// Reads a relations file: one relation a line, `t1 t2 x y z roll pitch yaw` (seconds, m,
/// rad); blank lines and `#` comments are skipped. z, roll and pitch must be finite (they
/// are ignored in 2D).
///
/// # Errors
/// I/O errors and malformed lines, naming file and line.
pub fn read_relations(path: &Path) -> Result<Vec<Relation>, RelationsError> {
    let file = std::fs::File::open(path).map_err(|source| RelationsError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_relations(std::io::BufReader::new(file), path)
}

/// Parses relations text; `path` is used in messages only.
///
/// # Errors
/// See [`read_relations`].
pub fn parse_relations(reader: impl BufRead, path: &Path) -> Result<Vec<Relation>, RelationsError> {
    let mut out = Vec::new();
    for (i, line) in reader.lines().enumerate() {
        let line_no = i + 1;
        let line = line.map_err(|source| RelationsError::Io {
            path: path.to_owned(),
            source,
        })?;
        let text = line.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let bad = |what: String| RelationsError::Line {
            path: path.to_owned(),
            line: line_no,
            what,
        };
        let tokens: Vec<&str> = text.split_ascii_whitespace().collect();
        if tokens.len() != 8 {
            return Err(bad(format!(
                "{} fields, expected 8 (t1 t2 x y z roll pitch yaw)",
                tokens.len()
            )));
        }
        let t1_ns = parse_stamp_ns(tokens[0])
            .ok_or_else(|| bad(format!("t1 is not a stamp: {:?}", tokens[0])))?;
        let t2_ns = parse_stamp_ns(tokens[1])
            .ok_or_else(|| bad(format!("t2 is not a stamp: {:?}", tokens[1])))?;
        let mut v = [0.0f64; 6];
        for (k, name) in ["x", "y", "z", "roll", "pitch", "yaw"].iter().enumerate() {
            let t = tokens[2 + k];
            v[k] = t
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(format!("{name} is not a finite number: {t:?}")))?;
        }
        out.push(Relation {
            t1_ns,
            t2_ns,
            t1_from_t2: Pose2::new(v[0], v[1], v[5]),
        });
    }
    Ok(out)
}

/// Mean and sample standard deviation (n-1 in the denominator; 0 for fewer than 2 values).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
}

impl MeanStd {
    #[must_use]
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self {
                mean: f64::NAN,
                std: f64::NAN,
            };
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = if values.len() < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        Self { mean, std }
    }
}

/// The error of one matched relation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RelationError {
    pub t1_ns: u64,
    pub t2_ns: u64,
    pub dx_m: f64,
    pub dy_m: f64,
    pub dtheta_rad: f64,
}

impl RelationError {
    #[must_use]
    pub fn translation_m(&self) -> f64 {
        self.dx_m.hypot(self.dy_m)
    }
    #[must_use]
    pub fn rotation_deg(&self) -> f64 {
        self.dtheta_rad.abs().to_degrees()
    }
}

/// The metric over all matched relations.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RelationReport {
    pub relations: usize,
    pub matched: usize,
    /// Largest |relation stamp − matched trajectory stamp| over the matched relations (s).
    pub max_stamp_gap_s: f64,
    pub tolerance_s: f64,
    /// `|(dx, dy)|`, m.
    pub translation_m: MeanStd,
    /// `dx² + dy²`, m².
    pub translation_squared_m2: MeanStd,
    /// `|dθ|`, degrees.
    pub rotation_deg: MeanStd,
    /// `dθ²`, degrees².
    pub rotation_squared_deg2: MeanStd,
    /// Largest translational error, m.
    pub max_translation_m: f64,
    #[serde(skip)]
    pub errors: Vec<RelationError>,
}

/// A trajectory as the metric sees it: one stamp per pose, in any order.
#[derive(Debug, Clone, Copy)]
pub struct Stamped<'a> {
    pub stamps_ns: &'a [u64],
    pub poses: &'a [Pose2],
}

/// Index of the trajectory stamp nearest to `t_ns`, if within `tolerance_ns`; returns the
/// gap too.
fn nearest(stamps_ns: &[u64], t_ns: u64, tolerance_ns: u64) -> Option<(usize, u64)> {
    let i = stamps_ns.partition_point(|&s| s < t_ns);
    let mut best: Option<(usize, u64)> = None;
    for j in [i.checked_sub(1), Some(i)].into_iter().flatten() {
        if let Some(&s) = stamps_ns.get(j) {
            let gap = s.abs_diff(t_ns);
            if gap <= tolerance_ns && best.is_none_or(|(_, g)| gap < g) {
                best = Some((j, gap));
            }
        }
    }
    best
}

/// Evaluates a trajectory against relations.
#[must_use]
pub fn evaluate(
    trajectory: Stamped<'_>,
    relations: &[Relation],
    tolerance_ns: u64,
) -> RelationReport {
    // Stamps sorted with their pose index (logs like intel have stamps out of order).
    let mut order: Vec<usize> =
        (0..trajectory.stamps_ns.len().min(trajectory.poses.len())).collect();
    order.sort_by_key(|&i| trajectory.stamps_ns[i]);
    let sorted: Vec<u64> = order.iter().map(|&i| trajectory.stamps_ns[i]).collect();
    let mut errors = Vec::with_capacity(relations.len());
    let mut max_gap_ns = 0u64;
    for r in relations {
        let (Some((j1, g1)), Some((j2, g2))) = (
            nearest(&sorted, r.t1_ns, tolerance_ns),
            nearest(&sorted, r.t2_ns, tolerance_ns),
        ) else {
            continue;
        };
        let (i1, i2) = (order[j1], order[j2]);
        max_gap_ns = max_gap_ns.max(g1).max(g2);
        let est = trajectory.poses[i1].between(&trajectory.poses[i2]);
        let gt = r.t1_from_t2;
        errors.push(RelationError {
            t1_ns: r.t1_ns,
            t2_ns: r.t2_ns,
            dx_m: gt.x_m - est.x_m,
            dy_m: gt.y_m - est.y_m,
            dtheta_rad: normalize_angle(gt.theta_rad - est.theta_rad),
        });
    }
    let t: Vec<f64> = errors.iter().map(RelationError::translation_m).collect();
    let t2: Vec<f64> = t.iter().map(|v| v * v).collect();
    let r: Vec<f64> = errors.iter().map(RelationError::rotation_deg).collect();
    let r2: Vec<f64> = r.iter().map(|v| v * v).collect();
    RelationReport {
        relations: relations.len(),
        matched: errors.len(),
        max_stamp_gap_s: max_gap_ns as f64 * 1e-9,
        tolerance_s: tolerance_ns as f64 * 1e-9,
        translation_m: MeanStd::of(&t),
        translation_squared_m2: MeanStd::of(&t2),
        rotation_deg: MeanStd::of(&r),
        rotation_squared_deg2: MeanStd::of(&r2),
        max_translation_m: t.iter().copied().fold(0.0, f64::max),
        errors,
    }
}
