//! The simulated mesh of the lockstep mission: what a node publishes reaches another
//! node when the radio model (and the scenario on top of it) says so.
//!
//! Every tick [`SimNet::update`] recomputes every pair's link from the nodes' positions
//! and the walls between them (`crate::radio`), imposes the scenario's cuts, dead nodes
//! and extra loss, and derives the multi-hop topology (relays and robots carrying a relay
//! route, plain peers do not). [`SimNet::publish`] then decides, for every node whose
//! subscriptions intersect the key (zenoh's own key-expression intersection), whether
//! the message arrives and when:
//!
//! - not reachable now → dropped (`unreachable`);
//! - lost with the route's end-to-end loss ratio (seeded RNG) → dropped (`lost`);
//! - otherwise it is serialised at the route's bottleneck rate behind what the same
//!   sender already queued for the same receiver, and delivered after the route's
//!   latency; a backlog beyond [`NetOptions::max_backlog_ns`] drops it (`overflow`),
//!   except control traffic, which is never dropped by the budget.
//!
//! Liveliness is reachability: [`SimNet::liveliness_changes`] reports, per observer and
//! subject, when one started or stopped reaching the other. Everything iterates in a
//! fixed order and draws from one seeded RNG, so a run is reproducible.
//!
//! A node can be inactive ([`SimNet::set_active`]): a relay still carried by a robot has
//! its slot in the mesh from the start (so node indices and scenario names never move)
//! but no links and no place in the partitions until it is dropped. With
//! [`NetOptions::mesh_disabled`] every link is cut (the robots map alone).

use std::collections::BTreeMap;

use meshslam_agent::node::{Outbound, TrafficClass};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use zenoh::key_expr::{OwnedKeyExpr, keyexpr};

use crate::radio::{LinkTable, RadioConfig, RadioEnvironment, RadioError, RadioModel, Topology};
use crate::scenario::ScenarioState;

/// Mesh parameters beyond the radio's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetOptions {
    /// A sender→receiver queue longer than this drops new non-control messages.
    pub max_backlog_ns: u64,
    /// Cut every link, every tick: no node reaches another.
    pub mesh_disabled: bool,
}

impl Default for NetOptions {
    fn default() -> Self {
        Self {
            max_backlog_ns: 1_000_000_000,
            mesh_disabled: false,
        }
    }
}

/// One node of the mesh.
#[derive(Debug, Clone)]
pub struct NetNode {
    /// Scenario name (`robot-1`, `relay-1`, `console-0`).
    pub name: String,
    /// Whether it routes for others (relay, robot carrying a relay).
    pub router: bool,
    /// What it subscribes to.
    pub subscriptions: Vec<OwnedKeyExpr>,
}

/// A message arriving at `to`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Delivery {
    pub to: usize,
    pub from: usize,
    pub key: String,
    pub bytes: Vec<u8>,
    pub class: TrafficClass,
}

/// Counters of one traffic class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ClassStats {
    /// Messages published and their bytes (once per publication).
    pub published: u64,
    pub published_bytes: u64,
    /// Per receiver: delivered, and dropped for each reason.
    pub delivered: u64,
    pub delivered_bytes: u64,
    pub unreachable: u64,
    pub lost: u64,
    pub overflow: u64,
}

fn class_name(c: TrafficClass) -> &'static str {
    match c {
        TrafficClass::Control => "control",
        TrafficClass::Pose => "pose",
        TrafficClass::Submap => "submap",
        TrafficClass::Sensor => "sensor",
    }
}

/// See the module docs.
pub struct SimNet {
    nodes: Vec<NetNode>,
    options: NetOptions,
    radio: RadioModel,
    rng: ChaCha8Rng,
    links: Option<LinkTable>,
    topology: Option<Topology>,
    queue: BTreeMap<(u64, u64), Delivery>,
    next_seq: u64,
    busy_until_ns: BTreeMap<(usize, usize), u64>,
    told_alive: BTreeMap<(usize, usize), bool>,
    stats: BTreeMap<&'static str, ClassStats>,
    /// Partitions (sorted node-name groups) whenever they changed: (time, groups).
    partitions: Vec<(u64, Vec<Vec<String>>)>,
    /// Whether each node is in the mesh (see the module docs).
    active: Vec<bool>,
    /// Per node: deliveries it forwarded as an intermediate hop.
    forwarded: Vec<u64>,
}

impl std::fmt::Debug for SimNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimNet")
            .field("nodes", &self.nodes.len())
            .field("queued", &self.queue.len())
            .finish_non_exhaustive()
    }
}

impl SimNet {
    /// # Errors
    /// An invalid radio configuration.
    pub fn new(
        nodes: Vec<NetNode>,
        radio: RadioConfig,
        options: NetOptions,
        seed: u64,
    ) -> Result<Self, RadioError> {
        let n = nodes.len();
        Ok(Self {
            nodes,
            options,
            radio: RadioModel::new(radio, seed ^ 0x5ad1_0000)?,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x0e70_0000),
            links: None,
            topology: None,
            queue: BTreeMap::new(),
            next_seq: 0,
            busy_until_ns: BTreeMap::new(),
            told_alive: BTreeMap::new(),
            stats: BTreeMap::new(),
            partitions: Vec::new(),
            active: vec![true; n],
            forwarded: vec![0; n],
        })
    }

    /// Takes `node` into the mesh or out of it (from the next [`update`](Self::update)).
    pub fn set_active(&mut self, node: usize, active: bool) {
        if let Some(a) = self.active.get_mut(node) {
            *a = active;
        }
    }

    pub fn is_active(&self, node: usize) -> bool {
        self.active.get(node).copied().unwrap_or(false)
    }

    pub fn options(&self) -> &NetOptions {
        &self.options
    }

    /// Per node: deliveries it forwarded for others as an intermediate hop.
    pub fn forwarded(&self) -> &[u64] {
        &self.forwarded
    }

    pub fn nodes(&self) -> &[NetNode] {
        &self.nodes
    }

    /// This tick's links (after the scenario), once [`update`](Self::update) ran.
    pub fn links(&self) -> Option<&LinkTable> {
        self.links.as_ref()
    }

    pub fn reachable(&self, a: usize, b: usize) -> bool {
        self.topology.as_ref().is_some_and(|t| t.reachable(a, b))
    }

    /// Traffic counters by class name.
    pub fn stats(&self) -> &BTreeMap<&'static str, ClassStats> {
        &self.stats
    }

    /// Partition changes over the run.
    pub fn partitions(&self) -> &[(u64, Vec<Vec<String>>)] {
        &self.partitions
    }

    /// Recomputes the links and the topology for this tick.
    ///
    /// # Errors
    /// A non-finite position.
    pub fn update(
        &mut self,
        now_ns: u64,
        env: &dyn RadioEnvironment,
        positions_m: &[[f64; 2]],
        scenario: &ScenarioState,
    ) -> Result<(), RadioError> {
        let mut links = self.radio.tick(env, positions_m)?.clone();
        scenario.apply(&mut links);
        for node in 0..links.node_count() {
            if self.options.mesh_disabled || !self.is_active(node) {
                links.cut_node(node);
            }
        }
        let routers: Vec<bool> = self.nodes.iter().map(|n| n.router).collect();
        let topology = Topology::new(&links, &routers)?;
        let groups: Vec<Vec<String>> = topology
            .partitions()
            .into_iter()
            .map(|g| {
                g.into_iter()
                    .filter(|&i| self.is_active(i))
                    .map(|i| self.nodes[i].name.clone())
                    .collect::<Vec<String>>()
            })
            .filter(|g| !g.is_empty())
            .collect();
        if self
            .partitions
            .last()
            .is_none_or(|(_, last)| *last != groups)
        {
            self.partitions.push((now_ns, groups));
        }
        self.links = Some(links);
        self.topology = Some(topology);
        Ok(())
    }

    /// Publishes `out` from node `from` at `now_ns`.
    pub fn publish(&mut self, now_ns: u64, from: usize, out: &Outbound) {
        let class = class_name(out.class);
        let s = self.stats.entry(class).or_default();
        s.published += 1;
        s.published_bytes += out.bytes.len() as u64;
        let Ok(key) = keyexpr::new(out.key.as_str()) else {
            tracing::error!(key = %out.key, "not a key expression; message dropped");
            return;
        };
        let receivers: Vec<usize> = (0..self.nodes.len())
            .filter(|&to| {
                to != from
                    && self.nodes[to]
                        .subscriptions
                        .iter()
                        .any(|sub| sub.intersects(key))
            })
            .collect();
        for to in receivers {
            let route = match (&self.topology, &self.links) {
                (Some(t), Some(l)) => t.route(l, from, to),
                _ => None,
            };
            let s = self.stats.entry(class).or_default();
            let Some(route) = route else {
                s.unreachable += 1;
                continue;
            };
            // Draw for every candidate delivery so the stream does not depend on loss.
            let draw: f64 = self.rng.random();
            if draw < route.loss {
                s.lost += 1;
                continue;
            }
            let bytes = out.bytes.len() as f64;
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let tx_ns = if route.rate_kbps > 0.0 {
                (bytes * 8.0 / route.rate_kbps * 1e6) as u64
            } else {
                u64::MAX / 4
            };
            let busy = self.busy_until_ns.entry((from, to)).or_insert(0);
            let start = (*busy).max(now_ns);
            if start - now_ns > self.options.max_backlog_ns && out.class != TrafficClass::Control {
                s.overflow += 1;
                continue;
            }
            *busy = start.saturating_add(tx_ns);
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let latency_ns = (route.latency_ms * 1e6) as u64;
            let at = busy.saturating_add(latency_ns);
            s.delivered += 1;
            s.delivered_bytes += out.bytes.len() as u64;
            for &hop in route.nodes.iter().skip(1).rev().skip(1) {
                if let Some(f) = self.forwarded.get_mut(hop) {
                    *f += 1;
                }
            }
            self.queue.insert(
                (at, self.next_seq),
                Delivery {
                    to,
                    from,
                    key: out.key.clone(),
                    bytes: out.bytes.clone(),
                    class: out.class,
                },
            );
            self.next_seq += 1;
        }
    }

    /// Messages arriving by `now_ns`, in arrival order.
    pub fn due(&mut self, now_ns: u64) -> Vec<Delivery> {
        let later = self.queue.split_off(&(now_ns.saturating_add(1), 0));
        let due = std::mem::replace(&mut self.queue, later);
        due.into_values().collect()
    }

    /// Drops what is queued for or from `node` (it was killed).
    pub fn forget(&mut self, node: usize) {
        self.queue.retain(|_, d| d.to != node && d.from != node);
        self.busy_until_ns
            .retain(|&(a, b), _| a != node && b != node);
    }

    /// `(observer, subject, alive)` for every pair whose reachability changed since the
    /// last call (all pairs on the first call), in order.
    pub fn liveliness_changes(&mut self) -> Vec<(usize, usize, bool)> {
        let n = self.nodes.len();
        let mut out = Vec::new();
        for a in 0..n {
            for b in 0..n {
                if a == b {
                    continue;
                }
                let now = self.reachable(a, b);
                let before = self.told_alive.insert((a, b), now);
                if before != Some(now) {
                    out.push((a, b, now));
                }
            }
        }
        out
    }
}
