//! The reader-independent result of reading a log: one time-ordered stream of sensor events
//! plus what was learnt about the log on the way.

use std::path::PathBuf;

use meshslam_slam::{GyroInput, LaserScanInput, OdometryInput, Pose2, SonarInput};

/// One sensor reading, whatever log it came from.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorEvent {
    Odometry(OdometryInput),
    Gyro(GyroInput),
    Sonar(SonarInput),
    Laser(LaserScanInput),
}

impl SensorEvent {
    /// The reading's time stamp in the log's own clock (ns since the Unix epoch for the
    /// supported logs).
    #[must_use]
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Self::Odometry(o) => o.stamp_ns,
            Self::Gyro(g) => g.stamp_ns,
            Self::Sonar(s) => s.stamp_ns,
            Self::Laser(l) => l.stamp_ns,
        }
    }

    /// Order of events that share a stamp: motion first, then the sensors that observe from
    /// the resulting pose.
    fn kind_rank(&self) -> u8 {
        match self {
            Self::Odometry(_) => 0,
            Self::Gyro(_) => 1,
            Self::Sonar(_) => 2,
            Self::Laser(_) => 3,
        }
    }
}

/// Sorts events by stamp (stable; equal stamps ordered odometry, gyro, sonar, laser) and
/// returns how many events were out of stamp order before sorting.
pub fn sort_by_stamp(events: &mut [SensorEvent]) -> usize {
    let out_of_order = events
        .windows(2)
        .filter(|w| w[1].stamp_ns() < w[0].stamp_ns())
        .count();
    events.sort_by_key(|e| (e.stamp_ns(), e.kind_rank()));
    out_of_order
}

/// The file formats the readers understand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LogFormat {
    /// ROS 1 bag, version 2.0.
    RosBag,
    /// CARMEN text log (plain or gzip).
    Carmen,
}

/// A record the reader skipped in `--skip-malformed` mode.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SkippedRecord {
    /// Where it was: `line N` or `chunk C message M`.
    pub location: String,
    pub reason: String,
}

/// What the reader learnt about the log.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LogMeta {
    pub source: PathBuf,
    pub format: LogFormat,
    pub num_scans: usize,
    pub num_odometry: usize,
    pub num_gyro: usize,
    pub num_sonar: usize,
    /// The laser mounting used for every scan (from tf_static or CARMEN parameters;
    /// identity when the log does not say).
    pub robot_from_laser: Pose2,
    /// Where `robot_from_laser` came from.
    pub laser_offset_source: String,
    /// Events whose stamp was smaller than their predecessor's, in the order the reader
    /// produced them (before the final sort).
    pub out_of_order_stamps: usize,
    /// Number of skipped records (only non-zero in skip-malformed mode).
    pub skipped_count: usize,
    /// The first few skipped records, with reasons.
    pub skipped_examples: Vec<SkippedRecord>,
    /// Records of kinds the reader does not use (e.g. CARMEN PARAM or unknown messages).
    pub ignored_records: usize,
}

/// How many skipped records are kept with their reasons.
pub const MAX_SKIPPED_EXAMPLES: usize = 20;

impl LogMeta {
    pub(crate) fn new(source: PathBuf, format: LogFormat) -> Self {
        Self {
            source,
            format,
            num_scans: 0,
            num_odometry: 0,
            num_gyro: 0,
            num_sonar: 0,
            robot_from_laser: Pose2::IDENTITY,
            laser_offset_source: "none in log: identity".to_owned(),
            out_of_order_stamps: 0,
            skipped_count: 0,
            skipped_examples: Vec::new(),
            ignored_records: 0,
        }
    }

    pub(crate) fn record_skip(&mut self, location: String, reason: String) {
        self.skipped_count += 1;
        if self.skipped_examples.len() < MAX_SKIPPED_EXAMPLES {
            self.skipped_examples
                .push(SkippedRecord { location, reason });
        }
    }

    pub(crate) fn count(&mut self, events: &[SensorEvent]) {
        self.num_scans = 0;
        self.num_odometry = 0;
        self.num_gyro = 0;
        self.num_sonar = 0;
        for e in events {
            match e {
                SensorEvent::Odometry(_) => self.num_odometry += 1,
                SensorEvent::Gyro(_) => self.num_gyro += 1,
                SensorEvent::Sonar(_) => self.num_sonar += 1,
                SensorEvent::Laser(_) => self.num_scans += 1,
            }
        }
    }
}

/// A whole log read into memory, events in stamp order.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorLog {
    pub events: Vec<SensorEvent>,
    pub meta: LogMeta,
}

impl SensorLog {
    /// The laser scans in order.
    pub fn scans(&self) -> impl Iterator<Item = &LaserScanInput> {
        self.events.iter().filter_map(|e| match e {
            SensorEvent::Laser(l) => Some(l),
            _ => None,
        })
    }

    /// The odometry readings in order.
    pub fn odometry(&self) -> impl Iterator<Item = &OdometryInput> {
        self.events.iter().filter_map(|e| match e {
            SensorEvent::Odometry(o) => Some(o),
            _ => None,
        })
    }

    /// Keeps only the events up to and including the `max_scans`-th laser scan.
    pub fn truncate_to_scans(&mut self, max_scans: usize) {
        let mut seen = 0usize;
        let mut cut = self.events.len();
        for (i, e) in self.events.iter().enumerate() {
            if matches!(e, SensorEvent::Laser(_)) {
                seen += 1;
                if seen == max_scans {
                    cut = i + 1;
                    break;
                }
            }
        }
        if max_scans == 0 {
            cut = 0;
        }
        self.events.truncate(cut);
        self.meta.count(&self.events);
    }
}
