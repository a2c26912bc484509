//! Dataset readers: ROS 1 bags and CARMEN logs into one time-ordered stream of
//! [`SensorEvent`]s, plus where the benchmark data lives.

pub mod carmen;
mod log;
pub mod mrclam;
pub mod ros1;
pub mod rosbag;

pub use log::{
    LogFormat, LogMeta, MAX_SKIPPED_EXAMPLES, SensorEvent, SensorLog, SkippedRecord,
    count_backwards, repair_stamps,
};

use std::path::{Path, PathBuf};

/// Why a log could not be read. Every variant names the file and, where it applies, the
/// line or record.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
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
    #[error("{path}: {location}: {what}")]
    Record {
        path: PathBuf,
        location: String,
        what: String,
    },
    #[error("{path}: {what}")]
    File { path: PathBuf, what: String },
}

/// Reader options shared by all formats.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Skip malformed records and count them (in [`LogMeta::skipped_count`]) instead of
    /// failing on the first one.
    pub skip_malformed: bool,
    /// How events are ordered when the log's stamps are not monotonic in record order.
    pub order: EventOrder,
}

/// Event ordering for logs whose stamps run backwards in record order (the intel log:
/// about one message in twenty, by ~0.4 s).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventOrder {
    /// All events merged by their stamps as the log wrote them (default). Measured on the
    /// intel bag, raw odometry interpolated this way agrees best with the ground-truth
    /// relations (first 1500 scans: 0.031 m against 0.044 m for `record`), so the stamps
    /// are what scans and odometry are consistently associated by.
    #[default]
    Stamp,
    /// Each sensor stream kept in record order (bag `header.seq`, text line order) with
    /// backward stamps repaired ([`repair_stamps`]), then merged by repaired stamp.
    Record,
}

/// Reads a log, choosing the reader from the file name and content (a `.bag` file or one
/// starting with `#ROSBAG` is a bag; anything else is read as CARMEN text, gzip-compressed
/// or not).
///
/// # Errors
/// When the file cannot be read or a record is malformed (unless skipping).
pub fn read_log(path: &Path, options: ReadOptions) -> Result<SensorLog, DatasetError> {
    let mut head = [0u8; 13];
    let n = {
        use std::io::Read;
        let mut f = std::fs::File::open(path).map_err(|source| DatasetError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mut filled = 0;
        while filled < head.len() {
            let k = f
                .read(&mut head[filled..])
                .map_err(|source| DatasetError::Io {
                    path: path.to_owned(),
                    source,
                })?;
            if k == 0 {
                break;
            }
            filled += k;
        }
        filled
    };
    let is_bag_name = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("bag"));
    if is_bag_name || head[..n].starts_with(b"#ROSBAG") {
        rosbag::read_bag(path, options)
    } else {
        carmen::read_carmen(path, options)
    }
}

/// The folder with the benchmark datasets: `$MESHSLAM_DATASETS` if set, else
/// `<workspace root>/../shared/datasets`, where the workspace root is the ancestor of this
/// crate's manifest directory that holds `Cargo.lock`. `None` when the folder is missing.
#[must_use]
pub fn datasets_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("MESHSLAM_DATASETS") {
        let dir = PathBuf::from(dir);
        return dir.is_dir().then_some(dir);
    }
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest
        .ancestors()
        .find(|a| a.join("Cargo.lock").is_file())?;
    let dir = root.parent()?.join("shared").join("datasets");
    dir.is_dir().then_some(dir)
}

/// Parses a decimal seconds string (`976052905.167303`) into integer nanoseconds without
/// going through floating point, so stamps round-trip exactly. Returns `None` for anything
/// but a non-negative decimal number with at most 9 fractional digits... more digits are
/// truncated (sub-nanosecond).
#[must_use]
pub fn parse_stamp_ns(text: &str) -> Option<u64> {
    let (int_part, frac_part) = match text.split_once('.') {
        Some((i, f)) => (i, f),
        None => (text, ""),
    };
    if int_part.is_empty() && frac_part.is_empty() {
        return None;
    }
    if !int_part.bytes().all(|b| b.is_ascii_digit())
        || !frac_part.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let secs: u64 = if int_part.is_empty() {
        0
    } else {
        int_part.parse().ok()?
    };
    let mut nanos: u64 = 0;
    for i in 0..9 {
        let digit = frac_part
            .as_bytes()
            .get(i)
            .map_or(0, |b| u64::from(b - b'0'));
        nanos = nanos * 10 + digit;
    }
    secs.checked_mul(1_000_000_000)?.checked_add(nanos)
}

/// Formats nanoseconds as decimal seconds: 6 fractional digits when the stamp is a whole
/// number of microseconds (what the CARMEN-era logs carry), else 9.
#[must_use]
pub fn format_stamp_s(stamp_ns: u64) -> String {
    let secs = stamp_ns / 1_000_000_000;
    let nanos = stamp_ns % 1_000_000_000;
    if nanos.is_multiple_of(1000) {
        format!("{secs}.{:06}", nanos / 1000)
    } else {
        format!("{secs}.{nanos:09}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_round_trip_exactly() {
        assert_eq!(
            parse_stamp_ns("976052905.167303"),
            Some(976_052_905_167_303_000)
        );
        assert_eq!(parse_stamp_ns("1.5"), Some(1_500_000_000));
        assert_eq!(parse_stamp_ns("12"), Some(12_000_000_000));
        assert_eq!(parse_stamp_ns("0.1234567891"), Some(123_456_789));
        assert_eq!(parse_stamp_ns("-1.0"), None);
        assert_eq!(parse_stamp_ns("1e3"), None);
        assert_eq!(parse_stamp_ns(""), None);
        assert_eq!(format_stamp_s(976_052_905_167_303_000), "976052905.167303");
        assert_eq!(format_stamp_s(1_000_000_001), "1.000000001");
    }
}
