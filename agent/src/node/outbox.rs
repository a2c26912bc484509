//! Everything the node sends goes through here: per-key sequence numbers, the envelope and
//! the one `encode`, and the per-stream publishing schedule.

use std::collections::HashMap;

use meshslam_wire::{Envelope, LaserScan, Message, NodeId, WireError, encode};

use super::{Outbound, TrafficClass};
use crate::config::Rates;

/// Sequence numbers per key and the encoder.
#[derive(Debug)]
pub struct Outbox {
    me: NodeId,
    seq: HashMap<String, u64>,
}

impl Outbox {
    pub fn new(me: NodeId) -> Self {
        Self {
            me,
            seq: HashMap::new(),
        }
    }

    /// Wraps `payload` in an envelope with the key's next sequence number and queues it
    /// in `out`. A payload that cannot be encoded (a bug: DTOs are built valid) is dropped
    /// with an ERROR: that sample is lost.
    pub fn push<P: Message>(
        &mut self,
        out: &mut Vec<Outbound>,
        key: String,
        stamp_ns: u64,
        payload: P,
        class: TrafficClass,
    ) {
        let seq = self.seq.entry(key.clone()).or_insert(0);
        let env = Envelope::new(self.me, *seq, stamp_ns, payload);
        *seq += 1;
        match encode(&env) {
            Ok(bytes) => out.push(Outbound { key, bytes, class }),
            Err(err) => tracing::error!(%key, %err, "cannot encode an outbound message; dropped"),
        }
    }
}

/// A stream published at a fixed rate.
#[derive(Debug, Clone, Copy)]
pub struct Due {
    period_ns: Option<u64>,
    next_due_ns: u64,
}

impl Due {
    pub fn new(hz: f64) -> Self {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let period_ns = (hz > 0.0 && hz.is_finite()).then(|| (1e9 / hz) as u64);
        Self {
            period_ns,
            next_due_ns: 0,
        }
    }

    /// Whether a sample is due at `now_ns`; schedules the next one. After a stall the
    /// cadence restarts instead of bursting.
    pub fn due(&mut self, now_ns: u64) -> bool {
        let Some(period) = self.period_ns else {
            return false;
        };
        if now_ns < self.next_due_ns {
            return false;
        }
        self.next_due_ns = if self.next_due_ns == 0 || now_ns - self.next_due_ns > period {
            now_ns + period
        } else {
            self.next_due_ns + period
        };
        true
    }
}

/// The schedule of the periodic streams.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    pub scan: Due,
    pub odom: Due,
    pub gyro: Due,
    pub pose: Due,
    pub status: Due,
}

impl Schedule {
    pub fn new(rates: &Rates) -> Self {
        Self {
            scan: Due::new(rates.scan_hz),
            odom: Due::new(rates.odom_hz),
            gyro: Due::new(rates.gyro_hz),
            pose: Due::new(rates.pose_hz),
            status: Due::new(rates.status_hz),
        }
    }
}

/// A scan as the wire carries it.
#[allow(clippy::cast_possible_truncation)]
pub fn wire_scan(scan: &meshslam_slam::LaserScanInput) -> Result<LaserScan, WireError> {
    LaserScan::from_ranges_m(
        scan.angle_min_rad as f32,
        scan.angle_increment_rad as f32,
        scan.range_max_m as f32,
        &scan.ranges_m,
    )
}
