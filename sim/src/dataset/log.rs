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

/// Sorts events by stamp (stable; equal stamps ordered odometry, gyro, sonar, laser).
pub fn sort_by_stamp(events: &mut [SensorEvent]) {
    events.sort_by_key(|e| (e.stamp_ns(), e.kind_rank()));
}

/// Number of steps where a stamp is smaller than its predecessor's.
#[must_use]
pub fn count_backwards(stamps: &[u64]) -> usize {
    stamps.windows(2).filter(|w| w[1] < w[0]).count()
}

/// Repairs the stamps of one sensor stream given in its true (record) order so that they
/// never decrease, and returns how many were changed.
///
/// Logs such as the intel log carry single stamps that are off by a fraction of a second
/// (about one odometry message a second is stamped ~0.4 s late): the record order is right
/// and the stamp is wrong, so sorting by stamp would scramble the motion. A stamp that is
/// larger than its successor's while its neighbours are in order (or smaller than its
/// predecessor's, symmetrically) is replaced by the midpoint of its neighbours; whatever is
/// still decreasing after that is clamped to its predecessor's stamp.
pub fn repair_stamps(stamps: &mut [u64]) -> usize {
    let n = stamps.len();
    let mut changed = 0;
    for i in 0..n {
        let prev = i.checked_sub(1).map(|k| stamps[k]);
        let next = stamps.get(i + 1).copied();
        let s = stamps[i];
        let late =
            next.is_some_and(|nx| s > nx) && prev.is_none_or(|p| next.is_some_and(|nx| p <= nx));
        let early =
            prev.is_some_and(|p| s < p) && next.is_none_or(|nx| prev.is_some_and(|p| nx >= p));
        if late || early {
            stamps[i] = match (prev, next) {
                (Some(p), Some(nx)) => p + (nx - p) / 2,
                (None, Some(nx)) => nx,
                (Some(p), None) => p,
                (None, None) => s,
            };
            changed += 1;
        }
    }
    for i in 1..n {
        if stamps[i] < stamps[i - 1] {
            stamps[i] = stamps[i - 1];
            changed += 1;
        }
    }
    changed
}

/// Builds a log from per-sensor streams, each in record order (bag `header.seq`, text line
/// order), and counts stamps that run backwards. [`super::EventOrder::Stamp`]: merges all
/// by stamp. [`super::EventOrder::Record`]: repairs non-monotonic stamps per stream
/// ([`repair_stamps`]), keeps the scans' original stamps in [`SensorLog::scan_stamps_ns`],
/// and merges the streams by repaired stamp.
pub(crate) fn assemble(
    mut odometry: Vec<OdometryInput>,
    mut scans: Vec<LaserScanInput>,
    mut meta: LogMeta,
    order: super::EventOrder,
) -> SensorLog {
    let scan_stamps_ns: Vec<u64> = scans.iter().map(|s| s.stamp_ns).collect();
    let mut odom_stamps: Vec<u64> = odometry.iter().map(|o| o.stamp_ns).collect();
    meta.out_of_order_stamps = count_backwards(&scan_stamps_ns) + count_backwards(&odom_stamps);
    meta.order = order;
    if order == super::EventOrder::Stamp {
        let mut events: Vec<SensorEvent> = Vec::with_capacity(odometry.len() + scans.len());
        events.extend(odometry.into_iter().map(SensorEvent::Odometry));
        events.extend(scans.into_iter().map(SensorEvent::Laser));
        sort_by_stamp(&mut events);
        meta.count(&events);
        let scan_stamps_ns = events
            .iter()
            .filter(|e| matches!(e, SensorEvent::Laser(_)))
            .map(SensorEvent::stamp_ns)
            .collect();
        return SensorLog {
            events,
            meta,
            scan_stamps_ns,
        };
    }
    let mut repaired_scans = scan_stamps_ns.clone();
    meta.repaired_stamps = repair_stamps(&mut repaired_scans) + repair_stamps(&mut odom_stamps);
    for (s, t) in scans.iter_mut().zip(repaired_scans) {
        s.stamp_ns = t;
    }
    for (o, t) in odometry.iter_mut().zip(odom_stamps) {
        o.stamp_ns = t;
    }
    let mut events: Vec<SensorEvent> = Vec::with_capacity(odometry.len() + scans.len());
    events.extend(odometry.into_iter().map(SensorEvent::Odometry));
    events.extend(scans.into_iter().map(SensorEvent::Laser));
    // Stable: each stream is non-decreasing now, so its order is kept.
    sort_by_stamp(&mut events);
    meta.count(&events);
    SensorLog {
        events,
        meta,
        scan_stamps_ns,
    }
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
    /// Steps where a stamp was smaller than its predecessor's in the same sensor stream, in
    /// record order (bag `header.seq`, text line order).
    pub out_of_order_stamps: usize,
    /// Stamps changed by [`repair_stamps`] in `record` order (the engine sees the repaired
    /// stamps; outputs and the metric use the original ones).
    pub repaired_stamps: usize,
    /// The event order used.
    pub order: super::EventOrder,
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
            repaired_stamps: 0,
            order: super::EventOrder::Stamp,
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
    /// Events in non-decreasing stamp order (stamps repaired where the log's were out of
    /// order, see [`repair_stamps`]).
    pub events: Vec<SensorEvent>,
    pub meta: LogMeta,
    /// The scans' stamps as the log wrote them, one per scan in event order: what outputs
    /// and ground truth refer to.
    pub scan_stamps_ns: Vec<u64>,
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
        let cut = self.end_of_scan(max_scans);
        self.events.truncate(cut);
        self.scan_stamps_ns.truncate(max_scans);
        self.meta.count(&self.events);
    }

    /// Index just past the `n`-th laser scan's event (0 for `n` = 0; the end when the log
    /// has fewer scans).
    fn end_of_scan(&self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        let mut seen = 0usize;
        for (i, e) in self.events.iter().enumerate() {
            if matches!(e, SensorEvent::Laser(_)) {
                seen += 1;
                if seen == n {
                    return i + 1;
                }
            }
        }
        self.events.len()
    }

    /// Drops the first `scans` laser scans and every event before the next one: the log
    /// then starts where a robot switched on mid-run would (what the merge command's later
    /// segments see).
    pub fn skip_scans(&mut self, scans: usize) {
        if scans == 0 {
            return;
        }
        let cut = self.end_of_scan(scans);
        self.events.drain(..cut);
        self.scan_stamps_ns
            .drain(..scans.min(self.scan_stamps_ns.len()));
        self.meta.count(&self.events);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(stamp_ns: u64) -> LaserScanInput {
        LaserScanInput {
            stamp_ns,
            angle_min_rad: 0.0,
            angle_increment_rad: 0.01,
            range_max_m: 10.0,
            ranges_m: vec![1.0; 3],
            robot_from_laser: Pose2::IDENTITY,
        }
    }

    fn odom(stamp_ns: u64) -> OdometryInput {
        OdometryInput {
            stamp_ns,
            odom_from_robot: Pose2::IDENTITY,
        }
    }

    #[test]
    fn skip_and_truncate_cut_at_scans() {
        let log = || {
            assemble(
                (0..6).map(|i| odom(i * 100 + 50)).collect(),
                (0..6).map(|i| scan(i * 100)).collect(),
                LogMeta::new(PathBuf::from("t"), LogFormat::Carmen),
                super::super::EventOrder::Stamp,
            )
        };
        let mut l = log();
        l.skip_scans(2);
        assert_eq!(l.scan_stamps_ns, vec![200, 300, 400, 500]);
        // The log starts with the odometry after the second scan.
        assert_eq!(l.events.first().map(SensorEvent::stamp_ns), Some(150));
        assert_eq!(l.meta.num_scans, 4);
        l.truncate_to_scans(1);
        assert_eq!(l.scan_stamps_ns, vec![200]);
        assert_eq!(l.events.last().map(SensorEvent::stamp_ns), Some(200));
        let mut all = log();
        all.skip_scans(9);
        assert!(all.events.is_empty() && all.scan_stamps_ns.is_empty());
    }

    #[test]
    fn single_late_and_early_stamps_are_repaired_to_the_midpoint() {
        // The intel pattern: one message stamped ~0.4 s late.
        let mut s = vec![840, 941, 1404, 1140, 1240];
        assert_eq!(repair_stamps(&mut s), 1);
        assert_eq!(s, vec![840, 941, 1040, 1140, 1240]);
        let mut s = vec![100, 200, 50, 400];
        assert_eq!(repair_stamps(&mut s), 1);
        assert_eq!(s, vec![100, 200, 300, 400]);
        let mut s = vec![500, 100, 200];
        assert_eq!(repair_stamps(&mut s), 1);
        assert_eq!(s, vec![100, 100, 200]);
        let mut ok = vec![1, 2, 2, 3];
        assert_eq!(repair_stamps(&mut ok), 0);
        // Anything worse is clamped: never decreasing afterwards.
        let mut bad = vec![10, 9, 8, 7, 6];
        repair_stamps(&mut bad);
        assert!(bad.windows(2).all(|w| w[0] <= w[1]), "{bad:?}");
    }
}
