//! Traffic shaping shared by the TCP and UDP paths: a token bucket and loss draws.

use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tokio::time::Instant;

/// Token bucket in bytes. Taking more than is there runs into debt that the caller waits
/// off, so chunks larger than the burst are still paced at the rate.
#[derive(Debug)]
pub(crate) struct TokenBucket {
    tokens: f64,
    last: Instant,
}

impl TokenBucket {
    pub(crate) fn new() -> Self {
        Self {
            tokens: 0.0,
            last: Instant::now(),
        }
    }

    /// How long to wait before sending `bytes` at `rate_kbps` with a `burst_bytes` bucket
    /// (the bytes are taken now).
    pub(crate) fn take(&mut self, bytes: usize, rate_kbps: f64, burst_bytes: f64) -> Duration {
        let now = Instant::now();
        let rate_bytes_per_s = rate_kbps * 1000.0 / 8.0;
        let elapsed_s = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + elapsed_s * rate_bytes_per_s).min(burst_bytes);
        self.tokens -= bytes as f64;
        if self.tokens >= 0.0 {
            Duration::ZERO
        } else {
            Duration::from_secs_f64(-self.tokens / rate_bytes_per_s)
        }
    }
}

/// A byte stream cannot lose bytes: loss on TCP becomes the retransmissions the sender's
/// TCP would do. Each lost try costs one retransmission timeout, doubling (RFC 6298
/// back-off), at most `max_tries` (then the chunk gets through, as TCP keeps trying).
pub(crate) fn retransmission_delay(
    rng: &mut ChaCha8Rng,
    loss: f64,
    rto: Duration,
    max_tries: u32,
) -> (Duration, u32) {
    let mut extra = Duration::ZERO;
    let mut tries = 0;
    while tries < max_tries && loss > 0.0 && rng.random_bool(loss.min(1.0)) {
        extra += rto * 2u32.saturating_pow(tries);
        tries += 1;
    }
    (extra, tries)
}
