//! The userspace forwarder: a real TCP and UDP proxy on 127.0.0.1 per link, through which
//! one node's connection to another goes, with delay, rate (token bucket), loss and cut.
//!
//! Node `a` dials the proxy's `listen_addr` instead of `b`'s endpoint; the proxy dials `b`.
//! - Delay: every chunk (TCP) or datagram (UDP) is released `delay_ms` after it was read.
//! - Rate: a token bucket per direction (burst: `burst_ms` at the rate, at least
//!   `min_burst_bytes`).
//! - Loss: UDP datagrams are dropped with probability `loss`. A TCP byte stream cannot
//!   lose bytes, so TCP loss is modelled as the retransmissions the sender would do: a
//!   chunk is "lost" with probability `loss` per try and each try costs one retransmission
//!   timeout, doubling; later chunks wait behind it (head-of-line blocking).
//! - Cut: [`CutMode::Freeze`] stops forwarding and reading (the sockets stay open, as a
//!   radio that lost its link: the endpoints' own timeouts fire), UDP datagrams are
//!   dropped; [`CutMode::Close`] closes every TCP connection of the link. In both modes a
//!   connection attempted while the link is cut is refused (no handshake crosses a dead
//!   link). Heal resumes forwarding / accepting.
//!
//! Buffers are bounded: `queue_chunks` chunks of `chunk_bytes` per TCP direction (then the
//! reader stops, which back-pressures the sender), `udp_queue_datagrams` per UDP direction
//! (then datagrams are dropped and counted). The proxy's own TCP sockets can get small kernel
//! buffers (`tcp_socket_buffer_bytes`), as a radio modem holds little: what the link cannot
//! carry yet then waits in the sender rather than in the proxy's loopback socket buffer
//! (autotuned to megabytes, first in, first out). Off by default: on the serial-radio
//! e2e it did not change the teleop tail (docs/benchmarks.md).

mod shape;
mod tcp;
mod udp;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tokio::net::UdpSocket;
use tokio::sync::watch;
use tokio::task::AbortHandle;

use super::{BackendKind, Capabilities, ImpairError, Impairment, LinkImpairment, Target};

/// What a cut does to the link's TCP connections.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CutMode {
    Freeze,
    Close,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    Tcp,
    Udp,
}

/// Forwarder parameters (defaults suit Zenoh over loopback).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ForwarderConfig {
    pub chunk_bytes: usize,
    pub queue_chunks: usize,
    pub udp_queue_datagrams: usize,
    pub max_udp_sessions: usize,
    pub burst_ms: f64,
    pub min_burst_bytes: f64,
    pub tcp_rto_ms: f64,
    pub tcp_max_tries: u32,
    pub cut_mode: CutMode,
    /// SO_RCVBUF and SO_SNDBUF of the proxy's TCP sockets (Linux doubles the value, and
    /// clamps it to its minimum); `None`: the kernel's autotuning (megabytes on loopback).
    pub tcp_socket_buffer_bytes: Option<u32>,
    /// Seed of the loss draws (each link adds its number).
    pub seed: u64,
}

impl Default for ForwarderConfig {
    fn default() -> Self {
        Self {
            chunk_bytes: 16 * 1024,
            queue_chunks: 32,
            udp_queue_datagrams: 256,
            max_udp_sessions: 64,
            burst_ms: 10.0,
            min_burst_bytes: 3000.0,
            tcp_rto_ms: 200.0,
            tcp_max_tries: 6,
            cut_mode: CutMode::Freeze,
            tcp_socket_buffer_bytes: None,
            seed: 0,
        }
    }
}

impl ForwarderConfig {
    pub(crate) fn burst_bytes(&self, rate_kbps: f64) -> f64 {
        (rate_kbps * 1000.0 / 8.0 * self.burst_ms / 1000.0).max(self.min_burst_bytes)
    }

    pub(crate) fn rto(&self) -> Duration {
        Duration::from_secs_f64(self.tcp_rto_ms.max(0.0) / 1000.0)
    }
}

/// One proxied link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProxyLink {
    pub a: String,
    pub b: String,
    pub transport: Transport,
    /// Where `a` connects (instead of `upstream`).
    pub listen_addr: SocketAddr,
    pub upstream: SocketAddr,
}

/// Counters of one link. "Forward" is `a` -> `b` (towards `upstream`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub forward_bytes: u64,
    pub reverse_bytes: u64,
    pub datagrams_forwarded: u64,
    /// TCP connections accepted.
    pub connections: u64,
    /// TCP connections closed because of a cut ([`CutMode::Close`]), or refused because
    /// they were attempted while the link was cut (either mode).
    pub closed_by_cut: u64,
    /// TCP: modelled retransmissions (each a lost try).
    pub retransmissions: u64,
    /// TCP: the delay those retransmissions added in the reverse direction (`b` -> `a`),
    /// in milliseconds, summed over chunks (later chunks wait behind a delayed one too).
    pub reverse_retransmit_delay_ms: u64,
    /// UDP datagrams dropped by the loss draw.
    pub dropped_loss: u64,
    /// UDP datagrams dropped because the queue was full (rate too low for the load).
    pub dropped_queue: u64,
    /// UDP datagrams dropped while the link was cut.
    pub dropped_cut: u64,
}

#[derive(Debug, Default)]
pub(crate) struct Counters {
    forward_bytes: AtomicU64,
    reverse_bytes: AtomicU64,
    datagrams_forwarded: AtomicU64,
    connections: AtomicU64,
    closed_by_cut: AtomicU64,
    retransmissions: AtomicU64,
    reverse_retransmit_delay_ms: AtomicU64,
    dropped_loss: AtomicU64,
    dropped_queue: AtomicU64,
    dropped_cut: AtomicU64,
}

fn bump(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}

impl Counters {
    fn snapshot(&self) -> LinkStats {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        LinkStats {
            forward_bytes: g(&self.forward_bytes),
            reverse_bytes: g(&self.reverse_bytes),
            datagrams_forwarded: g(&self.datagrams_forwarded),
            connections: g(&self.connections),
            closed_by_cut: g(&self.closed_by_cut),
            retransmissions: g(&self.retransmissions),
            reverse_retransmit_delay_ms: g(&self.reverse_retransmit_delay_ms),
            dropped_loss: g(&self.dropped_loss),
            dropped_queue: g(&self.dropped_queue),
            dropped_cut: g(&self.dropped_cut),
        }
    }
}

/// Direction of traffic on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Dir {
    Forward,
    Reverse,
}

/// What a link's tasks share.
#[derive(Debug, Clone)]
pub(crate) struct Shared {
    pub(crate) params: watch::Receiver<LinkImpairment>,
    pub(crate) counters: Arc<Counters>,
    pub(crate) rng: Arc<Mutex<ChaCha8Rng>>,
    pub(crate) config: Arc<ForwarderConfig>,
}

impl Shared {
    pub(crate) fn add_bytes(&self, dir: Dir, n: usize) {
        let c = match dir {
            Dir::Forward => &self.counters.forward_bytes,
            Dir::Reverse => &self.counters.reverse_bytes,
        };
        bump(c, n as u64);
    }

    /// Forwarding is paused: frozen by a cut, or a zero rate.
    pub(crate) fn blocked(&self, imp: &LinkImpairment) -> bool {
        (imp.cut && self.config.cut_mode == CutMode::Freeze) || imp.rate_kbps == Some(0.0)
    }

    /// Waits until forwarding is not paused (returns at once when it is not).
    pub(crate) async fn wait_flowing(&self, params: &mut watch::Receiver<LinkImpairment>) {
        loop {
            let imp = *params.borrow_and_update();
            if !self.blocked(&imp) {
                return;
            }
            if params.changed().await.is_err() {
                // The link was removed; its tasks are being aborted.
                std::future::pending::<()>().await;
            }
        }
    }

    /// Draws whether this datagram is lost (UDP).
    pub(crate) fn draw_loss(&self, loss: f64) -> bool {
        use rand::Rng;
        if loss <= 0.0 {
            return false;
        }
        match self.rng.lock() {
            Ok(mut rng) => rng.random_bool(loss.min(1.0)),
            Err(poisoned) => poisoned.into_inner().random_bool(loss.min(1.0)),
        }
    }

    /// Modelled TCP retransmission delay for one chunk.
    pub(crate) fn tcp_loss_delay(&self, loss: f64, dir: Dir) -> Duration {
        let (rto, tries) = (self.config.rto(), self.config.tcp_max_tries);
        let (extra, n) = match self.rng.lock() {
            Ok(mut rng) => shape::retransmission_delay(&mut rng, loss, rto, tries),
            Err(p) => shape::retransmission_delay(&mut p.into_inner(), loss, rto, tries),
        };
        bump(&self.counters.retransmissions, u64::from(n));
        if dir == Dir::Reverse {
            let ms = u64::try_from(extra.as_millis()).unwrap_or(u64::MAX);
            bump(&self.counters.reverse_retransmit_delay_ms, ms);
        }
        extra
    }
}

#[derive(Debug)]
struct LinkEntry {
    info: ProxyLink,
    params: watch::Sender<LinkImpairment>,
    counters: Arc<Counters>,
    task: AbortHandle,
}

/// The userspace forwarder backend. Create it inside a tokio runtime; dropping it stops
/// every proxy.
#[derive(Debug)]
pub struct Forwarder {
    config: Arc<ForwarderConfig>,
    links: Mutex<Vec<LinkEntry>>,
}

impl Forwarder {
    pub fn new(config: ForwarderConfig) -> Self {
        Self {
            config: Arc::new(config),
            links: Mutex::new(Vec::new()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<LinkEntry>> {
        self.links.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Starts a proxy for the link `a` -> `b` on 127.0.0.1 (a free port) towards
    /// `upstream`; returns where `a` must connect.
    pub async fn add_link(
        &self,
        a: &str,
        b: &str,
        transport: Transport,
        upstream: SocketAddr,
    ) -> Result<ProxyLink, ImpairError> {
        let io = |context: &str| {
            let context = format!("{context} for link {a}-{b}");
            move |source| ImpairError::Io { context, source }
        };
        let (tx, rx) = watch::channel(LinkImpairment::NONE);
        let counters = Arc::new(Counters::default());
        let number = self.lock().len() as u64;
        let shared = Shared {
            params: rx,
            counters: counters.clone(),
            rng: Arc::new(Mutex::new(ChaCha8Rng::seed_from_u64(
                self.config.seed.wrapping_add(number),
            ))),
            config: self.config.clone(),
        };
        let (listen_addr, task) = match transport {
            Transport::Tcp => {
                let listener = tcp::listener(self.config.tcp_socket_buffer_bytes)
                    .map_err(io("bind TCP proxy"))?;
                let addr = listener.local_addr().map_err(io("TCP proxy address"))?;
                (addr, tokio::spawn(tcp::serve(listener, upstream, shared)))
            }
            Transport::Udp => {
                let socket = UdpSocket::bind("127.0.0.1:0")
                    .await
                    .map_err(io("bind UDP proxy"))?;
                let addr = socket.local_addr().map_err(io("UDP proxy address"))?;
                (addr, tokio::spawn(udp::serve(socket, upstream, shared)))
            }
        };
        let info = ProxyLink {
            a: a.to_owned(),
            b: b.to_owned(),
            transport,
            listen_addr,
            upstream,
        };
        tracing::debug!(?info, "forwarder link started");
        self.lock().push(LinkEntry {
            info: info.clone(),
            params: tx,
            counters,
            task: task.abort_handle(),
        });
        Ok(info)
    }

    pub fn links(&self) -> Vec<ProxyLink> {
        self.lock().iter().map(|e| e.info.clone()).collect()
    }

    /// Counters of the link `a`-`b` (either order; summed over its transports).
    pub fn stats(&self, a: &str, b: &str) -> Option<LinkStats> {
        let target = Target::link(a, b);
        let links = self.lock();
        let mut found = links
            .iter()
            .filter(|e| matches(&e.info, &target))
            .peekable();
        found.peek()?;
        Some(found.fold(LinkStats::default(), |acc, e| {
            add(acc, e.counters.snapshot())
        }))
    }

    /// The impairment currently set on the link `a`-`b`.
    pub fn current(&self, a: &str, b: &str) -> Option<LinkImpairment> {
        let target = Target::link(a, b);
        self.lock()
            .iter()
            .find(|e| matches(&e.info, &target))
            .map(|e| *e.params.borrow())
    }
}

fn add(x: LinkStats, y: LinkStats) -> LinkStats {
    LinkStats {
        forward_bytes: x.forward_bytes + y.forward_bytes,
        reverse_bytes: x.reverse_bytes + y.reverse_bytes,
        datagrams_forwarded: x.datagrams_forwarded + y.datagrams_forwarded,
        connections: x.connections + y.connections,
        closed_by_cut: x.closed_by_cut + y.closed_by_cut,
        retransmissions: x.retransmissions + y.retransmissions,
        reverse_retransmit_delay_ms: x.reverse_retransmit_delay_ms + y.reverse_retransmit_delay_ms,
        dropped_loss: x.dropped_loss + y.dropped_loss,
        dropped_queue: x.dropped_queue + y.dropped_queue,
        dropped_cut: x.dropped_cut + y.dropped_cut,
    }
}

fn matches(link: &ProxyLink, target: &Target) -> bool {
    match target {
        Target::Link { a, b } => (link.a == *a && link.b == *b) || (link.a == *b && link.b == *a),
        Target::Node(n) => link.a == *n || link.b == *n,
    }
}

impl Drop for Forwarder {
    fn drop(&mut self) {
        for e in self.lock().iter() {
            e.task.abort();
        }
    }
}

impl Impairment for Forwarder {
    fn kind(&self) -> BackendKind {
        BackendKind::Userspace
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities {
            delay: true,
            rate: true,
            loss: true,
            cut: true,
            per_link: true,
            per_node: true,
        }
    }

    fn apply(&self, target: &Target, imp: &LinkImpairment) -> Result<(), ImpairError> {
        imp.validate()?;
        let links = self.lock();
        let mut any = false;
        for e in links.iter().filter(|e| matches(&e.info, target)) {
            e.params.send_replace(*imp);
            any = true;
        }
        if any {
            Ok(())
        } else {
            Err(ImpairError::UnknownTarget {
                backend: BackendKind::Userspace,
                target: target.clone(),
            })
        }
    }

    fn clear(&self, target: &Target) -> Result<(), ImpairError> {
        self.apply(target, &LinkImpairment::NONE)
    }
}
