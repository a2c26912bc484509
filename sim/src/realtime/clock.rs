//! The real-time mission's clock: nanoseconds since the mission started, on an injected
//! base clock. It reads 0 until [`MissionClock::start`]; the simulator paces its ticks by
//! it and gives it to the agents, so simulated time, sensor stamps and the agents' clocks
//! share one origin.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use meshslam_agent::clock::Clock;

/// A monotonic wall clock (nanoseconds since it was made).
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    origin: Instant,
}

impl MonotonicClock {
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

const NOT_STARTED: u64 = u64::MAX;

/// See the module docs.
#[derive(Debug)]
pub struct MissionClock {
    base: Arc<dyn Clock>,
    start_ns: AtomicU64,
}

impl MissionClock {
    pub fn new(base: Arc<dyn Clock>) -> Self {
        Self {
            base,
            start_ns: AtomicU64::new(NOT_STARTED),
        }
    }

    /// Mission time 0 is now.
    pub fn start(&self) {
        self.start_ns.store(self.base.now_ns(), Ordering::SeqCst);
    }
}

impl Clock for MissionClock {
    fn now_ns(&self) -> u64 {
        match self.start_ns.load(Ordering::SeqCst) {
            NOT_STARTED => 0,
            start => self.base.now_ns().saturating_sub(start),
        }
    }
}
