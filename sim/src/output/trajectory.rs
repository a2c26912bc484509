//! `trajectory.txt`: one line per scan, `stamp_s x y theta` (the log's own time; metres and
//! radians in the map frame).

use std::io::Write;
use std::path::Path;

use meshslam_slam::Pose2;

use super::OutputError;
use crate::dataset::format_stamp_s;

/// Writes the trajectory file.
///
/// # Errors
/// When the file cannot be written.
pub fn write_trajectory(
    path: &Path,
    stamps_ns: &[u64],
    poses: &[Pose2],
) -> Result<(), OutputError> {
    let file = std::fs::File::create(path).map_err(|e| OutputError::io(path, &e))?;
    let mut w = std::io::BufWriter::new(file);
    for (stamp, p) in stamps_ns.iter().zip(poses) {
        writeln!(
            w,
            "{} {:.6} {:.6} {:.6}",
            format_stamp_s(*stamp),
            p.x_m,
            p.y_m,
            p.theta_rad
        )
        .map_err(|e| OutputError::io(path, &e))?;
    }
    w.flush().map_err(|e| OutputError::io(path, &e))
}
