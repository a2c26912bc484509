//! Pacing of one browser's update stream to a byte budget.
//!
//! The link from the console to the operator's browser may be thin (a 100 kbit/s radio
//! hop to a laptop outside the site). If the console wrote updates faster than the link
//! drains them, they would queue in socket and proxy buffers and the picture would lag by
//! seconds, growing (bufferbloat). So each event stream keeps a token bucket over the bytes
//! it wrote and waits, instead of writing, while the bucket is empty. Waiting loses
//! nothing: the next update is computed from the stream's cursor, so it carries every
//! change since the last one sent, with only the latest pose of each robot: a slower
//! stream sends fewer, fuller updates.
//!
//! Unlike the agent's mesh budget (`meshslam_agent` runner), which drops whole messages by
//! class, this one only delays: browser updates are deltas that merge.

use std::time::{Duration, Instant};

/// A token bucket over bytes written; the clock is passed in.
#[derive(Debug, Clone)]
pub struct Pacer {
    rate_bytes_per_s: f64,
    burst_bytes: f64,
    tokens: f64,
    last: Option<Instant>,
}

impl Pacer {
    /// `rate_bytes_per_s` 0 means unpaced. The bucket starts full (`burst_bytes`).
    pub fn new(rate_bytes_per_s: u64, burst_bytes: u64) -> Self {
        #[allow(clippy::cast_precision_loss)]
        let (rate, burst) = (rate_bytes_per_s as f64, burst_bytes as f64);
        Self {
            rate_bytes_per_s: rate,
            burst_bytes: burst,
            tokens: burst,
            last: None,
        }
    }

    fn refill(&mut self, now: Instant) {
        if let Some(last) = self.last {
            let dt_s = now.saturating_duration_since(last).as_secs_f64();
            self.tokens = (self.tokens + dt_s * self.rate_bytes_per_s).min(self.burst_bytes);
        }
        self.last = Some(now);
    }

    /// Pays for `len` bytes written at `now` (the bucket may go negative: an update is
    /// never split).
    pub fn paid(&mut self, now: Instant, len: usize) {
        if self.rate_bytes_per_s <= 0.0 {
            return;
        }
        self.refill(now);
        #[allow(clippy::cast_precision_loss)]
        let len = len as f64;
        self.tokens -= len;
    }

    /// How long to wait at `now` before writing again: zero once the bucket is not
    /// negative.
    pub fn wait(&mut self, now: Instant) -> Duration {
        if self.rate_bytes_per_s <= 0.0 {
            return Duration::ZERO;
        }
        self.refill(now);
        if self.tokens >= 0.0 {
            Duration::ZERO
        } else {
            Duration::from_secs_f64(-self.tokens / self.rate_bytes_per_s)
        }
    }
}

impl Pacer {
    /// Bytes the bucket holds at `now` beyond a reserve of a quarter of the burst, for
    /// the lowest-priority part of an update (raw scans); unlimited when unpaced.
    pub fn spare_bytes(&mut self, now: Instant) -> usize {
        if self.rate_bytes_per_s <= 0.0 {
            return usize::MAX;
        }
        self.refill(now);
        let spare = self.tokens - 0.25 * self.burst_bytes;
        if spare > 0.0 {
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let spare = spare as usize;
            spare
        } else {
            0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stream_within_its_burst_never_waits() {
        let t0 = Instant::now();
        let mut p = Pacer::new(1_000, 4_000);
        p.paid(t0, 3_000);
        assert_eq!(p.wait(t0), Duration::ZERO);
    }

    #[test]
    fn an_overdrawn_bucket_waits_for_the_debt_at_the_rate() {
        let t0 = Instant::now();
        let mut p = Pacer::new(1_000, 1_000);
        p.paid(t0, 3_000);
        // 2000 bytes of debt at 1000 B/s.
        assert_eq!(p.wait(t0), Duration::from_secs(2));
        assert_eq!(
            p.wait(t0 + Duration::from_millis(1_500)),
            Duration::from_millis(500)
        );
        assert_eq!(p.wait(t0 + Duration::from_secs(2)), Duration::ZERO);
    }

    #[test]
    fn over_a_long_run_the_rate_is_the_budget() {
        let t0 = Instant::now();
        let mut p = Pacer::new(8_000, 2_000);
        let mut now = t0;
        let mut sent = 0usize;
        // A writer that sends 1500-byte updates as fast as the pacer lets it for 60 s.
        while now < t0 + Duration::from_secs(60) {
            now += p.wait(now);
            p.paid(now, 1_500);
            sent += 1_500;
            now += Duration::from_millis(1);
        }
        let rate = sent as f64 / now.duration_since(t0).as_secs_f64();
        assert!((rate - 8_000.0).abs() < 100.0, "{rate} B/s");
    }

    #[test]
    fn rate_zero_is_unpaced() {
        let t0 = Instant::now();
        let mut p = Pacer::new(0, 0);
        p.paid(t0, 1_000_000);
        assert_eq!(p.wait(t0), Duration::ZERO);
        assert_eq!(p.spare_bytes(t0), usize::MAX);
    }

    #[test]
    fn spare_bytes_keep_a_quarter_of_the_burst_in_reserve() {
        let t0 = Instant::now();
        let mut p = Pacer::new(1_000, 4_000);
        assert_eq!(p.spare_bytes(t0), 3_000);
        p.paid(t0, 3_500);
        assert_eq!(p.spare_bytes(t0), 0);
        // 500 + 1500 refilled = 2000 held, 1000 of them spare.
        assert_eq!(p.spare_bytes(t0 + Duration::from_millis(1_500)), 1_000);
    }
}
