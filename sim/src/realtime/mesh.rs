//! The real-time mission's mesh: every agent has its own Zenoh session (a peer listening
//! on 127.0.0.1), and every pair of mesh nodes (the robots and the console) is linked
//! through one proxy of the userspace impairment forwarder, which the radio model drives
//! every tick ([`MeshWiring::apply`]). Node `i` dials its proxies towards every node
//! `j > i` (one dialler per link); gossip and multicast scouting are off, so no session
//! can find a way around the forwarder.
//!
//! The console is the simulator's own session (the operator's station at home): it
//! receives what the robots publish for the console, through its proxies like any node.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::Context;
use meshslam_agent::node::Outbound;
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use meshslam_wire::MissionId;
use meshslam_wire::keys::{self, Topic};
use tokio::sync::mpsc;
use tracing::warn;
use zenoh::Session;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use crate::impair::{Forwarder, ForwarderConfig, Impairment, LinkImpairment, Target, Transport};
use crate::radio::LinkTable;

/// Messages queued from the console's subscriptions to the simulator's loop.
pub const CONSOLE_QUEUE: usize = 1024;

/// A free TCP port on 127.0.0.1, held by the returned listener: the caller keeps it while
/// it opens other sockets (the proxies), so none of them can be given the same port, and
/// drops it just before the session binds it (another process could still take it in
/// between, which makes that session fail to open).
fn reserve_addr() -> anyhow::Result<(std::net::TcpListener, SocketAddr)> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("find a free port")?;
    let addr = l.local_addr().context("free port address")?;
    Ok((l, addr))
}

/// One mesh node of the wiring.
#[derive(Debug, Clone)]
pub struct WiredNode {
    pub name: String,
    /// Its index among the radio model's nodes.
    pub radio_index: usize,
    pub listen: SocketAddr,
    /// The proxies it dials.
    pub connect: Vec<String>,
}

impl WiredNode {
    /// This node's mesh configuration (a peer; no scouting).
    pub fn mesh_config(&self) -> MeshConfig {
        MeshConfig {
            listen: vec![format!("tcp/{}", self.listen)],
            connect: self.connect.clone(),
            // Dial in the background: the other ends start at the same time.
            connect_timeout_ms: 0,
            multicast_scouting: false,
            gossip_scouting: false,
            ..MeshConfig::default()
        }
    }
}

/// See the module docs.
#[derive(Debug)]
pub struct MeshWiring {
    pub forwarder: Forwarder,
    pub nodes: Vec<WiredNode>,
    apply_errors: u64,
}

impl MeshWiring {
    /// Starts one proxy per pair of `nodes` (`(name, radio index)`).
    pub async fn start(nodes: &[(String, usize)], seed: u64) -> anyhow::Result<Self> {
        let forwarder = Forwarder::new(ForwarderConfig {
            seed,
            ..ForwarderConfig::default()
        });
        let mut wired: Vec<WiredNode> = Vec::with_capacity(nodes.len());
        // Held until every proxy listens: with 8 robots (45 proxies) a proxy was once
        // given a port just released for a session, which then could not listen.
        let mut reserved = Vec::with_capacity(nodes.len());
        for (name, radio_index) in nodes {
            let (listener, listen) = reserve_addr()?;
            reserved.push(listener);
            wired.push(WiredNode {
                name: name.clone(),
                radio_index: *radio_index,
                listen,
                connect: Vec::new(),
            });
        }
        for i in 0..wired.len() {
            for j in i + 1..wired.len() {
                let link = forwarder
                    .add_link(
                        &wired[i].name,
                        &wired[j].name,
                        Transport::Tcp,
                        wired[j].listen,
                    )
                    .await
                    .with_context(|| format!("proxy {}-{}", wired[i].name, wired[j].name))?;
                wired[i].connect.push(format!("tcp/{}", link.listen_addr));
            }
        }
        drop(reserved);
        Ok(Self {
            forwarder,
            nodes: wired,
            apply_errors: 0,
        })
    }

    /// Sets every proxied link to what the radio model says of it this tick.
    pub fn apply(&mut self, links: &LinkTable) {
        for (i, a) in self.nodes.iter().enumerate() {
            for b in &self.nodes[i + 1..] {
                let imp = links
                    .get(a.radio_index, b.radio_index)
                    .map_or(LinkImpairment::NONE, LinkImpairment::from_link);
                if let Err(err) = self.forwarder.apply(&Target::link(&a.name, &b.name), &imp) {
                    self.apply_errors += 1;
                    if self.apply_errors == 1 {
                        warn!(%err, a = a.name, b = b.name, "link impairment not applied");
                    }
                }
            }
        }
    }

    /// Bytes the proxies carried, both directions, all links.
    pub fn bytes_forwarded(&self) -> u64 {
        let mut total = 0;
        for (i, a) in self.nodes.iter().enumerate() {
            for b in &self.nodes[i + 1..] {
                if let Some(s) = self.forwarder.stats(&a.name, &b.name) {
                    total += s.forward_bytes + s.reverse_bytes;
                }
            }
        }
        total
    }
}

/// The console's session and what it subscribed to.
#[derive(Debug)]
pub struct ConsoleSession {
    session: Session,
    _subscribers: Vec<Subscriber<()>>,
    pub inbox: mpsc::Receiver<Vec<u8>>,
    /// Messages dropped on a full inbox.
    pub dropped: Arc<AtomicU64>,
}

impl ConsoleSession {
    /// Opens the console's peer session as wired, subscribed to the objects, poses and
    /// statuses of `mission`.
    pub async fn open(node: &WiredNode, mission: &MissionId) -> anyhow::Result<Self> {
        let session = open_session(&node.mesh_config(), MeshMode::Peer, "console-0")
            .await
            .context("open the console session")?;
        let (tx, inbox) = mpsc::channel(CONSOLE_QUEUE);
        let dropped = Arc::new(AtomicU64::new(0));
        let mut subscribers = Vec::new();
        for key in [
            keys::all_ooi(mission),
            keys::all_robots(mission, Topic::Pose),
            keys::all_robots(mission, Topic::Status),
        ] {
            let (tx, dropped) = (tx.clone(), dropped.clone());
            subscribers.push(
                session
                    .declare_subscriber(key)
                    .callback(move |sample: Sample| {
                        // A full inbox drops, counted (the streams supersede themselves).
                        if tx
                            .try_send(sample.payload().to_bytes().into_owned())
                            .is_err()
                        {
                            dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    })
                    .await
                    .map_err(|e| anyhow::anyhow!("console subscriber: {e}"))?,
            );
        }
        Ok(Self {
            session,
            _subscribers: subscribers,
            inbox,
            dropped,
        })
    }

    /// Publishes what the console sends (its map marks).
    pub async fn publish(&self, o: Outbound) {
        let put = self
            .session
            .put(o.key.clone(), o.bytes)
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .priority(zenoh::qos::Priority::DataHigh)
            .await;
        if let Err(err) = put {
            // Marks are published again every few seconds.
            warn!(key = o.key, %err, "the console could not publish");
        }
    }

    pub async fn close(self) {
        if let Err(err) = self.session.close().await {
            warn!(%err, "closing the console session failed");
        }
    }
}
