//! A lock-free "at most once per period" gate for WARN logs on hot paths (Zenoh callbacks,
//! the ingest loop), so a flood of bad messages cannot flood the log.

use std::sync::atomic::{AtomicU64, Ordering};

#[derive(Debug)]
pub struct RateLimiter {
    period_ns: u64,
    /// Time of the last allowed event plus one (0: never).
    last_ns: AtomicU64,
}

impl RateLimiter {
    pub const fn new(period_ns: u64) -> Self {
        Self {
            period_ns,
            last_ns: AtomicU64::new(0),
        }
    }

    /// True at most once per period (the first call always passes).
    pub fn allow(&self, now_ns: u64) -> bool {
        let last = self.last_ns.load(Ordering::Relaxed);
        if last != 0 && now_ns.saturating_sub(last - 1) < self.period_ns {
            return false;
        }
        self.last_ns
            .compare_exchange(
                last,
                now_ns.saturating_add(1),
                Ordering::Relaxed,
                Ordering::Relaxed,
            )
            .is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn allows_once_per_period() {
        let gate = RateLimiter::new(1_000);
        assert!(gate.allow(0));
        assert!(!gate.allow(1));
        assert!(!gate.allow(999));
        assert!(gate.allow(1_000));
        assert!(!gate.allow(1_500));
        assert!(gate.allow(5_000));
    }
}
