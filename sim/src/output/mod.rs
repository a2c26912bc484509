//! Files the `slam` command writes: the trajectory, the map (ROS map_server PGM + YAML, and
//! PNG) and the metrics JSON.

pub mod map;
pub mod metrics_json;
pub mod trajectory;

/// An output file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {what}")]
pub struct OutputError {
    pub path: std::path::PathBuf,
    pub what: String,
}

impl OutputError {
    pub(crate) fn io(path: &std::path::Path, e: &dyn std::fmt::Display) -> Self {
        Self {
            path: path.to_owned(),
            what: e.to_string(),
        }
    }
}
