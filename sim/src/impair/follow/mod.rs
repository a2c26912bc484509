//! `meshslam-sim impair-follow`: the host side of the radio model in a compose mission.
//!
//! The simulator container writes its link table ([`LinkFeed`], `--links-out`) to a
//! volume; this process, on the host as root, reads it every `--poll-ms` and applies each
//! new table to the containers' mesh interfaces with the [`PairwiseBackend`] (netem where
//! the kernel has it, else nftables drop + HTB rate; probed, and said which). Nodes are
//! mapped to compose services by name (`robot-N` → `agent-N`, `relay-N` → `relay-N`,
//! `console-0` → `console`; `--node NAME=SERVICE` overrides, `--node NAME=` leaves one
//! alone). A service that has no container yet, or whose container restarted (new
//! namespace), is resolved again; a bad or stale feed keeps the last rules and warns. On
//! exit (Ctrl-C, SIGTERM, `--duration-s`) every rule is removed unless `--keep-rules`.
//!
//! After each applied table it writes `--status FILE` ([`FollowStatus`], JSON, replaced
//! atomically): what it applied and where, for operators and the e2e test.

pub mod compose;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;
use tracing::{info, warn};

use super::feed::LinkFeed;
use super::{BackendKind, LinkImpairment, PairwiseBackend, probe, quantized};

/// `meshslam-sim impair-follow`.
#[derive(Debug, Clone, clap::Args)]
pub struct FollowArgs {
    /// The compose project (`docker-compose -p`; default: the directory of the compose
    /// file, `deploy`).
    #[arg(long = "compose-project", short = 'p', default_value = "deploy")]
    pub project: String,
    /// The link feed; default: `links.json` in the project's `sim-run` volume.
    #[arg(long)]
    pub links: Option<PathBuf>,
    /// The compose network that carries the mesh (its name ends with `_<NETWORK>`).
    #[arg(long, default_value = "mesh")]
    pub network: String,
    /// Map a feed node to a compose service (`robot-2=agent-2`), or leave it alone
    /// (`relay-3=`). Repeatable.
    #[arg(long = "node", value_name = "NAME=SERVICE")]
    pub nodes: Vec<String>,
    /// `auto` (netem if the kernel has it, else nft-tbf), `netem` or `nft-tbf`.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// How often the feed is read, ms.
    #[arg(long = "poll-ms", default_value_t = 250)]
    pub poll_ms: u64,
    /// Warn when the feed has not changed for this long (the simulator stopped?), s.
    #[arg(long = "stale-s", default_value_t = 10.0)]
    pub stale_s: f64,
    /// Stop after this many seconds (default: until Ctrl-C or SIGTERM).
    #[arg(long = "duration-s")]
    pub duration_s: Option<f64>,
    /// Write what was applied here after each table (JSON).
    #[arg(long)]
    pub status: Option<PathBuf>,
    /// Leave the rules in place on exit.
    #[arg(long)]
    pub keep_rules: bool,
}

/// One managed node in the status.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct NodeStatus {
    pub service: String,
    pub container: String,
    pub ip: String,
    pub dev: String,
    pub netns: String,
}

/// One pair as applied (quantized values).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PairStatus {
    pub a: String,
    pub b: String,
    pub cut: bool,
    pub loss: f64,
    pub rate_kbps: Option<f64>,
    pub delay_ms: f64,
}

/// What the follower has done (`--status`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FollowStatus {
    pub backend: BackendKind,
    /// Whether the radio model's delay is applied (netem) or dropped (nft+tbf).
    pub delay_applied: bool,
    pub feed: String,
    /// The feed `seq` being applied right now (the kernel may hold part of it), if any.
    pub applying: Option<u64>,
    /// The feed `seq` and `stamp_ns` last applied.
    pub seq: u64,
    pub stamp_ns: u64,
    /// Tables applied so far.
    pub tables: u64,
    /// Node rule sets (re)applied so far.
    pub node_updates: u64,
    /// Node applications that failed (retried).
    pub failures: u64,
    pub last_error: Option<String>,
    pub nodes: BTreeMap<String, NodeStatus>,
    /// Feed nodes with no service, or whose service has no container.
    pub unmanaged: Vec<String>,
    pub pairs: Vec<PairStatus>,
    /// Milliseconds from reading the feed to its last node applied, last table.
    pub apply_ms: f64,
}

/// The compose service of feed node `name` by the default mapping, if any.
pub fn default_service(name: &str) -> Option<String> {
    if let Some(n) = name.strip_prefix("robot-") {
        return Some(format!("agent-{n}"));
    }
    if name.starts_with("relay-") {
        return Some(name.to_owned());
    }
    (name == "console-0").then(|| "console".to_owned())
}

/// `NAME=SERVICE` overrides: `Some(service)` or `None` (leave the node alone).
pub fn parse_overrides(specs: &[String]) -> anyhow::Result<BTreeMap<String, Option<String>>> {
    specs
        .iter()
        .map(|s| {
            let (name, service) = s
                .split_once('=')
                .with_context(|| format!("--node {s:?}: expected NAME=SERVICE or NAME="))?;
            anyhow::ensure!(!name.is_empty(), "--node {s:?}: empty node name");
            Ok((
                name.to_owned(),
                (!service.is_empty()).then(|| service.to_owned()),
            ))
        })
        .collect()
}

fn choose_backend(spec: &str) -> anyhow::Result<BackendKind> {
    let host = probe();
    let wanted = match spec {
        "auto" => host.best_per_pair_backend().with_context(|| {
            format!("no per-pair kernel impairment on this host (run as root with tc, nft and HTB):\n{host}")
        })?,
        "netem" => BackendKind::Netem,
        "nft-tbf" => BackendKind::NftTbf,
        other => anyhow::bail!("--backend {other:?}: expected auto, netem or nft-tbf"),
    };
    host.supports_per_pair(wanted)
        .map_err(|why| anyhow::anyhow!("--backend {spec}: {wanted:?} cannot run here: {why}"))?;
    Ok(wanted)
}

/// The follower's state between feeds.
struct Follower {
    args: FollowArgs,
    overrides: BTreeMap<String, Option<String>>,
    backend: PairwiseBackend,
    kind: BackendKind,
    feed_path: PathBuf,
    /// Managed node → (service, resolved).
    managed: BTreeMap<String, (String, compose::Resolved)>,
    status: FollowStatus,
    last_seq: Option<u64>,
    last_change: Instant,
    stale_warned: bool,
    last_feed_error: Option<String>,
    last_resolve: Option<Instant>,
}

impl Follower {
    fn netns_name(&self, service: &str) -> String {
        format!("meshslam-{}-{service}", self.args.project)
    }

    fn service_of(&self, name: &str) -> Option<String> {
        match self.overrides.get(name) {
            Some(s) => s.clone(),
            None => default_service(name),
        }
    }

    /// Resolves every feed node's service that is not managed yet or whose container
    /// changed (restart: new id or pid); at most every 2 s unless `force`.
    async fn resolve(&mut self, feed: &LinkFeed, force: bool) {
        if !force
            && self
                .last_resolve
                .is_some_and(|t| t.elapsed() < Duration::from_secs(2))
        {
            return;
        }
        self.last_resolve = Some(Instant::now());
        let mut unmanaged = Vec::new();
        for name in &feed.nodes {
            let Some(service) = self.service_of(name) else {
                unmanaged.push(name.clone());
                continue;
            };
            let netns = self.netns_name(&service);
            match compose::resolve(&self.args.project, &service, &self.args.network, &netns).await {
                Ok(Some(r)) => {
                    let known = self.managed.get(name).map(|(_, k)| k);
                    if known != Some(&r) {
                        info!(node = %name, %service, ip = %r.node.ip, dev = %r.node.iface.dev, pid = r.pid, "impairing");
                        self.backend.set_node(name, r.node.clone());
                        self.managed.insert(name.clone(), (service, r));
                    }
                }
                Ok(None) => {
                    if self.managed.remove(name).is_some() {
                        warn!(node = %name, %service, "container gone: its links are not impaired until it is back");
                    }
                    unmanaged.push(name.clone());
                }
                Err(e) => {
                    warn!(node = %name, %service, "cannot resolve: {e:#}");
                    unmanaged.push(name.clone());
                }
            }
        }
        self.status.unmanaged = unmanaged;
        self.status.nodes = self
            .managed
            .iter()
            .map(|(name, (service, r))| {
                (
                    name.clone(),
                    NodeStatus {
                        service: service.clone(),
                        container: r.container.chars().take(12).collect(),
                        ip: r.node.ip.to_string(),
                        dev: r.node.iface.dev.clone(),
                        netns: r.node.iface.netns.clone().unwrap_or_default(),
                    },
                )
            })
            .collect();
    }

    /// Reads the feed; applies it when it is new. Returns whether a table was applied.
    async fn poll(&mut self) -> anyhow::Result<bool> {
        let started = Instant::now();
        let feed = match LinkFeed::read(&self.feed_path) {
            Ok(f) => {
                self.last_feed_error = None;
                f
            }
            Err(e) => {
                let text = e.to_string();
                if self.last_feed_error.as_deref() != Some(&text) {
                    warn!("{text}; keeping the last rules");
                    self.last_feed_error = Some(text);
                }
                return Ok(false);
            }
        };
        if self.last_seq == Some(feed.seq) {
            let stale = self.last_change.elapsed().as_secs_f64();
            if stale > self.args.stale_s && !self.stale_warned {
                warn!(
                    seq = feed.seq,
                    "the link feed has not changed for {stale:.0} s (the simulator stopped?); keeping the last rules"
                );
                self.stale_warned = true;
            }
            // Containers that restart between feeds are picked up here too.
            self.resolve(&feed, false).await;
            return Ok(false);
        }
        self.last_seq = Some(feed.seq);
        self.last_change = Instant::now();
        self.stale_warned = false;
        self.resolve(&feed, false).await;
        let delay = self.kind == BackendKind::Netem;
        let table: Vec<(String, String, LinkImpairment)> = feed
            .links
            .iter()
            .map(|l| {
                let imp = l.impairment();
                (
                    l.a.clone(),
                    l.b.clone(),
                    if delay { imp } else { imp.without_delay() },
                )
            })
            .collect();
        // Said before the kernel changes, so a reader of the status never takes rules
        // half-way to this table for the last one.
        self.status.applying = Some(feed.seq);
        if let Some(path) = &self.args.status {
            write_status(path, &self.status)?;
        }
        let out = tokio::task::block_in_place(|| self.backend.apply_table(&table));
        self.status.applying = None;
        let mut force = false;
        for (node, e) in &out.failed {
            warn!(%node, "rules not applied (resolving it again): {e}");
            self.status.last_error = Some(format!("{node}: {e}"));
            force = true;
        }
        if force {
            self.resolve(&feed, true).await;
        }
        let managed = |n: &str| self.managed.contains_key(n);
        self.status.pairs = table
            .iter()
            .filter(|(a, b, _)| managed(a) && managed(b))
            .map(|(a, b, imp)| {
                let q = quantized(imp);
                PairStatus {
                    a: a.clone(),
                    b: b.clone(),
                    cut: q.cut,
                    loss: q.loss,
                    rate_kbps: q.rate_kbps,
                    delay_ms: q.delay_ms,
                }
            })
            .collect();
        self.status.seq = feed.seq;
        self.status.stamp_ns = feed.stamp_ns;
        self.status.tables += 1;
        self.status.node_updates += out.changed.len() as u64;
        self.status.failures += out.failed.len() as u64;
        self.status.apply_ms = started.elapsed().as_secs_f64() * 1e3;
        tracing::debug!(seq = feed.seq, changed = ?out.changed, skipped = out.skipped_pairs, "table applied");
        if let Some(path) = &self.args.status {
            write_status(path, &self.status)?;
        }
        Ok(true)
    }
}

fn write_status(path: &Path, status: &FollowStatus) -> anyhow::Result<()> {
    let bytes = serde_json::to_vec_pretty(status).context("encode the status")?;
    super::feed::replace_file(path, &bytes).with_context(|| format!("write {}", path.display()))
}

/// Runs the follower until Ctrl-C, SIGTERM or `--duration-s`.
pub async fn follow(args: FollowArgs) -> anyhow::Result<FollowStatus> {
    anyhow::ensure!(
        (10..=60_000).contains(&args.poll_ms),
        "--poll-ms must be 10..=60000"
    );
    anyhow::ensure!(
        args.stale_s.is_finite() && args.stale_s > 0.0,
        "--stale-s must be > 0"
    );
    let overrides = parse_overrides(&args.nodes)?;
    let kind = choose_backend(&args.backend)?;
    let feed_path = match &args.links {
        Some(p) => p.clone(),
        None => compose::volume_path(&args.project, "sim-run")
            .await?
            .join("links.json"),
    };
    info!(
        backend = ?kind,
        feed = %feed_path.display(),
        project = %args.project,
        "following the radio model's link table"
    );
    if kind == BackendKind::NftTbf {
        info!(
            "no netem in this kernel: loss, cuts and rates are applied, the radio model's per-hop delay is not"
        );
    }
    let backend = PairwiseBackend::new(kind, BTreeMap::new())?;
    let mut f = Follower {
        status: FollowStatus {
            backend: kind,
            delay_applied: kind == BackendKind::Netem,
            feed: feed_path.display().to_string(),
            applying: None,
            seq: 0,
            stamp_ns: 0,
            tables: 0,
            node_updates: 0,
            failures: 0,
            last_error: None,
            nodes: BTreeMap::new(),
            unmanaged: Vec::new(),
            pairs: Vec::new(),
            apply_ms: 0.0,
        },
        args,
        overrides,
        backend,
        kind,
        feed_path,
        managed: BTreeMap::new(),
        last_seq: None,
        last_change: Instant::now(),
        stale_warned: false,
        last_feed_error: None,
        last_resolve: None,
    };
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("listen for SIGTERM")?;
    let until = f
        .args
        .duration_s
        .filter(|d| d.is_finite() && *d >= 0.0)
        .map(|d| Instant::now() + Duration::from_secs_f64(d));
    let poll = Duration::from_millis(f.args.poll_ms);
    let result = loop {
        if until.is_some_and(|t| Instant::now() >= t) {
            break Ok(());
        }
        if let Err(e) = f.poll().await {
            break Err(e);
        }
        tokio::select! {
            () = tokio::time::sleep(poll) => {}
            _ = tokio::signal::ctrl_c() => break Ok(()),
            _ = sigterm.recv() => break Ok(()),
        }
    };
    if f.args.keep_rules {
        info!("leaving the rules in place (--keep-rules)");
    } else if let Err(e) = tokio::task::block_in_place(|| f.backend.clear_all()) {
        warn!("could not remove every rule: {e}");
    }
    for (_, (service, _)) in std::mem::take(&mut f.managed) {
        compose::unlink_netns(&f.netns_name(&service));
    }
    info!(
        tables = f.status.tables,
        node_updates = f.status.node_updates,
        failures = f.status.failures,
        "stopped following the link table"
    );
    result.map(|()| f.status)
}

/// `meshslam-sim impair-follow`: its own runtime, then [`follow`].
pub fn run(args: &FollowArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("start the async runtime")?;
    runtime.block_on(follow(args.clone())).map(|_| ())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    #[test]
    fn feed_nodes_map_to_compose_services() {
        assert_eq!(default_service("robot-3").as_deref(), Some("agent-3"));
        assert_eq!(default_service("relay-2").as_deref(), Some("relay-2"));
        assert_eq!(default_service("console-0").as_deref(), Some("console"));
        assert_eq!(default_service("console-1"), None);
        let o = parse_overrides(&["robot-1=rover".into(), "relay-3=".into()]).unwrap();
        assert_eq!(o["robot-1"].as_deref(), Some("rover"));
        assert_eq!(o["relay-3"], None);
        assert!(parse_overrides(&["robot-1".into()]).is_err());
        assert!(parse_overrides(&["=agent-1".into()]).is_err());
    }
}
