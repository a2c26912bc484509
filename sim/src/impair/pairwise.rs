//! Per-pair kernel impairment: every node's mesh interface impaired towards each peer by
//! the peer's address, so one node can have a good link to a relay, a bad one to a robot
//! and none to another (what the radio model gives; docs/radio.md "Per-pair kernel
//! impairment").
//!
//! On each node's interface, inside its network namespace:
//! - an HTB root qdisc (`1:`) with one class per peer (`1:<0x10 + index>`) whose rate is
//!   the link's rate (unlimited links: 10 Gbit/s) and a default class `1:1` for everything
//!   else (the host, other networks);
//! - an nftables table `meshslam_radio_<dev>` whose egress chain puts each peer's packets
//!   in that peer's class (`meta priority set`: HTB takes `skb->priority` as the class, so
//!   no `tc filter` is needed), drops everything to a cut peer and, on the nft+tbf
//!   backend, a share of the packets to a lossy one (`numgen random`); its ingress chain
//!   drops everything from a cut peer, so a cut holds even where the other end is not
//!   managed;
//! - with netem ([`BackendKind::Netem`]), a netem qdisc under each peer class for the
//!   link's delay and loss. Without netem ([`BackendKind::NftTbf`]) there is no kernel
//!   delay: the backend refuses one ([`Impairment::apply`]); [`PairwiseBackend::apply_table`]
//!   callers strip it ([`LinkImpairment::without_delay`]) and say so.
//!
//! Each node's rules are rendered as text and re-applied only when the text changes
//! (values are [`quantized`] first), so following a radio model that changes every tick
//! costs a few `nft`/`tc` runs per second, not per tick. The table names differ from the
//! per-node backends' (`meshslam_impair_*`), so a hand-made cut (`deploy/impair.sh`)
//! stacks on top instead of replacing these rules; the root qdisc is shared, so do not
//! set a per-node rate at the same time.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::net::Ipv4Addr;
use std::sync::{Mutex, MutexGuard};

use super::command::run_in;
use super::nft_tbf::{clear_table_and_root, table_for};
use super::{
    BackendKind, Capabilities, ImpairError, Impairment, LinkImpairment, NodeInterface, Target,
};

/// A managed node: where its mesh traffic leaves it, and its address there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PairNode {
    pub iface: NodeInterface,
    pub ip: Ipv4Addr,
}

/// The HTB rate of a class that does not limit (and of the default class).
const UNLIMITED_RATE: &str = "10gbit";

/// Packets queued per link behind its rate (nft+tbf; netem has its own limit): about a
/// Wi-Fi driver's queue.
const LINK_QUEUE_PACKETS: u32 = 128;

/// The first peer class minor (1:1 is the default class).
const FIRST_PEER_MINOR: usize = 0x10;

/// The values as they are applied: loss in steps of 0.5 %, delay in whole ms, rate to two
/// significant digits (at least 8 kbit/s, HTB's floor); a cut link is only cut.
pub fn quantized(imp: &LinkImpairment) -> LinkImpairment {
    if imp.cut {
        return LinkImpairment {
            cut: true,
            ..LinkImpairment::NONE
        };
    }
    let rate_kbps = imp.rate_kbps.map(|r| {
        if r <= 8.0 {
            8.0
        } else {
            let step = 10f64.powf(r.log10().floor() - 1.0);
            (r / step).round() * step
        }
    });
    LinkImpairment {
        delay_ms: imp.delay_ms.round(),
        rate_kbps,
        loss: (imp.loss * 200.0).round() / 200.0,
        cut: false,
    }
}

/// What one node's kernel holds: the nft script and the tc class/leaf commands.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Rendered {
    nft: String,
    tc: String,
}

/// The result of [`PairwiseBackend::apply_table`].
#[derive(Debug, Default)]
pub struct TableApplied {
    /// Nodes whose rules changed and were applied.
    pub changed: Vec<String>,
    /// Nodes whose rules could not be applied (they are retried in full next time).
    pub failed: Vec<(String, ImpairError)>,
    /// Pairs naming a node this backend does not manage (left alone).
    pub skipped_pairs: usize,
}

#[derive(Debug, Default)]
struct Inner {
    nodes: BTreeMap<String, PairNode>,
    /// Keyed by the pair in name order.
    links: BTreeMap<(String, String), LinkImpairment>,
    /// What each node's kernel holds (absent: nothing known, apply in full).
    applied: BTreeMap<String, Rendered>,
}

/// See the module docs.
#[derive(Debug)]
pub struct PairwiseBackend {
    kind: BackendKind,
    inner: Mutex<Inner>,
}

fn pair_key(a: &str, b: &str) -> (String, String) {
    if a <= b {
        (a.to_owned(), b.to_owned())
    } else {
        (b.to_owned(), a.to_owned())
    }
}

/// The nftables table of the per-pair rules on `dev`.
pub fn radio_table_name(dev: &str) -> String {
    table_for("meshslam_radio", dev)
}

/// The tc handle minor (hex) of the class for the peer at `index` in name order.
fn peer_minor(index: usize) -> String {
    format!("{:x}", FIRST_PEER_MINOR + index)
}

/// Renders `node`'s rules: for each other node (`peers`, name order, with its index among
/// all nodes) the link's impairment.
fn render(kind: BackendKind, dev: &str, peers: &[(usize, Ipv4Addr, LinkImpairment)]) -> Rendered {
    let table = radio_table_name(dev);
    let dev_q = dev.replace('"', "");
    let mut egress = String::new();
    let mut ingress = String::new();
    let mut tc = String::new();
    for (index, ip, imp) in peers {
        let minor = peer_minor(*index);
        if imp.cut {
            let _ = writeln!(egress, "  oifname \"{dev_q}\" ip daddr {ip} counter drop");
            let _ = writeln!(ingress, "  iifname \"{dev_q}\" ip saddr {ip} counter drop");
        } else if kind == BackendKind::NftTbf {
            let n = (imp.loss * 10_000.0).round() as u32;
            if n > 0 {
                let _ = writeln!(
                    egress,
                    "  oifname \"{dev_q}\" ip daddr {ip} numgen random mod 10000 < {n} counter drop"
                );
            }
        }
        let _ = writeln!(
            egress,
            "  oifname \"{dev_q}\" ip daddr {ip} meta priority set 1:{minor} counter"
        );
        let rate = match imp.rate_kbps {
            Some(r) if !imp.cut => format!("{r:.0}kbit"),
            _ => UNLIMITED_RATE.to_owned(),
        };
        let _ = writeln!(
            tc,
            "class replace dev {dev} parent 1: classid 1:{minor} htb rate {rate} ceil {rate} quantum 1514"
        );
        if kind == BackendKind::NftTbf {
            // HTB's default leaf queue is as long as the device's txqueuelen, which is 0
            // on veth pairs (a queue of one packet): give each link a radio's queue.
            let _ = writeln!(
                tc,
                "qdisc replace dev {dev} parent 1:{minor} handle {minor}: pfifo limit {LINK_QUEUE_PACKETS}"
            );
        } else {
            let loss_pct = if imp.cut { 100.0 } else { imp.loss * 100.0 };
            let _ = writeln!(
                tc,
                "qdisc replace dev {dev} parent 1:{minor} handle {minor}: netem limit 10000 delay {:.0}ms loss {loss_pct:.1}%",
                imp.delay_ms
            );
        }
    }
    let nft = format!(
        "table inet {table}\ndelete table inet {table}\ntable inet {table} {{\n chain egress {{\n  type filter hook postrouting priority 0; policy accept;\n{egress} }}\n chain ingress {{\n  type filter hook prerouting priority 0; policy accept;\n{ingress} }}\n}}\n"
    );
    Rendered { nft, tc }
}

/// The tc commands that set up the root of `dev` (run before the classes the first time).
fn root_commands(dev: &str) -> String {
    format!(
        "qdisc replace dev {dev} root handle 1: htb default 1\nclass replace dev {dev} parent 1: classid 1:1 htb rate {UNLIMITED_RATE} ceil {UNLIMITED_RATE} quantum 1514\n"
    )
}

impl PairwiseBackend {
    /// A backend over `nodes`, with the netem ([`BackendKind::Netem`]) or the nft+tbf
    /// ([`BackendKind::NftTbf`]) kernel mechanisms. Nothing is touched until the first
    /// apply.
    ///
    /// # Errors
    /// `kind` is the userspace forwarder, which this backend is not.
    pub fn new(kind: BackendKind, nodes: BTreeMap<String, PairNode>) -> Result<Self, ImpairError> {
        if kind == BackendKind::Userspace {
            return Err(ImpairError::Unsupported {
                backend: kind,
                what: "per-pair kernel rules (use Netem or NftTbf)",
            });
        }
        Ok(Self {
            kind,
            inner: Mutex::new(Inner {
                nodes,
                ..Inner::default()
            }),
        })
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves plain data; go on with it.
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The managed nodes' names.
    pub fn node_names(&self) -> Vec<String> {
        self.lock().nodes.keys().cloned().collect()
    }

    /// The managed node `name`, if any.
    pub fn node(&self, name: &str) -> Option<PairNode> {
        self.lock().nodes.get(name).cloned()
    }

    /// Replaces where node `name` is (a container that restarted has a new namespace and
    /// maybe a new address); its rules and its peers' are applied in full next time.
    pub fn set_node(&self, name: &str, node: PairNode) {
        let mut inner = self.lock();
        inner.nodes.insert(name.to_owned(), node);
        inner.applied.clear();
    }

    /// Sets every pair's impairment at once (pairs not listed: no impairment) and applies
    /// what changed. A node that fails is reported and retried in full next time; the
    /// others are still applied.
    pub fn apply_table(&self, table: &[(String, String, LinkImpairment)]) -> TableApplied {
        let mut inner = self.lock();
        let mut out = TableApplied::default();
        let mut links = BTreeMap::new();
        for (a, b, imp) in table {
            if inner.nodes.contains_key(a) && inner.nodes.contains_key(b) && a != b {
                links.insert(pair_key(a, b), quantized(imp));
            } else {
                out.skipped_pairs += 1;
            }
        }
        inner.links = links;
        let names: Vec<String> = inner.nodes.keys().cloned().collect();
        for name in names {
            match self.sync_node(&mut inner, &name) {
                Ok(true) => out.changed.push(name),
                Ok(false) => {}
                Err(e) => out.failed.push((name, e)),
            }
        }
        out
    }

    /// Removes every rule of every managed node (tables and root qdiscs).
    ///
    /// # Errors
    /// The first node that could not be cleared (the others are still tried).
    pub fn clear_all(&self) -> Result<(), ImpairError> {
        let mut inner = self.lock();
        inner.links.clear();
        inner.applied.clear();
        let mut first = None;
        for node in inner.nodes.values() {
            if let Err(e) = clear_node(node)
                && first.is_none()
            {
                first = Some(e);
            }
        }
        first.map_or(Ok(()), Err)
    }

    /// Renders `name`'s rules and applies them if they differ from what its kernel holds.
    /// Returns whether anything was applied.
    fn sync_node(&self, inner: &mut Inner, name: &str) -> Result<bool, ImpairError> {
        let Some(node) = inner.nodes.get(name).cloned() else {
            return Err(ImpairError::UnknownTarget {
                backend: self.kind,
                target: Target::node(name),
            });
        };
        let peers: Vec<(usize, Ipv4Addr, LinkImpairment)> = inner
            .nodes
            .iter()
            .enumerate()
            .filter(|(_, (peer, _))| peer.as_str() != name)
            .map(|(index, (peer, p))| {
                let imp = inner
                    .links
                    .get(&pair_key(name, peer))
                    .copied()
                    .unwrap_or(LinkImpairment::NONE);
                (index, p.ip, imp)
            })
            .collect();
        let want = render(self.kind, &node.iface.dev, &peers);
        let held = inner.applied.remove(name);
        if held.as_ref() == Some(&want) {
            inner.applied.insert(name.to_owned(), want);
            return Ok(false);
        }
        let ns = node.iface.netns.as_deref();
        let tc = match &held {
            Some(h) if h.tc == want.tc => None,
            Some(_) => Some(want.tc.clone()),
            None => Some(root_commands(&node.iface.dev) + &want.tc),
        };
        if let Some(tc) = tc {
            run_in(ns, "tc", &["-batch", "-"], Some(&tc))?;
        }
        if held.as_ref().is_none_or(|h| h.nft != want.nft) {
            run_in(ns, "nft", &["-f", "-"], Some(&want.nft))?;
        }
        inner.applied.insert(name.to_owned(), want);
        Ok(true)
    }

    fn check(&self, imp: &LinkImpairment) -> Result<(), ImpairError> {
        imp.validate()?;
        if self.kind == BackendKind::NftTbf && imp.delay_ms > 0.0 && !imp.cut {
            return Err(ImpairError::Unsupported {
                backend: self.kind,
                what: "delay without netem (strip it with LinkImpairment::without_delay)",
            });
        }
        Ok(())
    }

    fn unknown(&self, target: &Target) -> ImpairError {
        ImpairError::UnknownTarget {
            backend: self.kind,
            target: target.clone(),
        }
    }

    /// The pairs `target` names, checked against the managed nodes.
    fn pairs_of(
        &self,
        inner: &Inner,
        target: &Target,
    ) -> Result<Vec<(String, String)>, ImpairError> {
        match target {
            Target::Link { a, b } => {
                if a == b || !inner.nodes.contains_key(a) || !inner.nodes.contains_key(b) {
                    return Err(self.unknown(target));
                }
                Ok(vec![pair_key(a, b)])
            }
            Target::Node(n) => {
                if !inner.nodes.contains_key(n) {
                    return Err(self.unknown(target));
                }
                Ok(inner
                    .nodes
                    .keys()
                    .filter(|m| *m != n)
                    .map(|m| pair_key(n, m))
                    .collect())
            }
        }
    }

    /// Applies every node touched by `pairs`; the first error after trying them all.
    fn sync_pairs(&self, inner: &mut Inner, pairs: &[(String, String)]) -> Result<(), ImpairError> {
        let mut touched: Vec<String> = pairs
            .iter()
            .flat_map(|(a, b)| [a.clone(), b.clone()])
            .collect();
        touched.sort();
        touched.dedup();
        let mut first = None;
        for name in touched {
            if let Err(e) = self.sync_node(inner, &name)
                && first.is_none()
            {
                first = Some(e);
            }
        }
        first.map_or(Ok(()), Err)
    }
}

/// Deletes `node`'s radio table and root qdisc ("nothing there" is success).
fn clear_node(node: &PairNode) -> Result<(), ImpairError> {
    clear_table_and_root(&node.iface, &radio_table_name(&node.iface.dev))
}

impl Impairment for PairwiseBackend {
    fn kind(&self) -> BackendKind {
        self.kind
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities {
            delay: self.kind == BackendKind::Netem,
            rate: true,
            loss: true,
            cut: true,
            per_link: true,
            per_node: true,
        }
    }

    fn apply(&self, target: &Target, imp: &LinkImpairment) -> Result<(), ImpairError> {
        self.check(imp)?;
        let mut inner = self.lock();
        let pairs = self.pairs_of(&inner, target)?;
        for p in &pairs {
            inner.links.insert(p.clone(), quantized(imp));
        }
        self.sync_pairs(&mut inner, &pairs)
    }

    fn clear(&self, target: &Target) -> Result<(), ImpairError> {
        let mut inner = self.lock();
        let pairs = self.pairs_of(&inner, target)?;
        for p in &pairs {
            inner.links.remove(p);
        }
        self.sync_pairs(&mut inner, &pairs)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    #[test]
    fn quantized_values_change_in_steps() {
        let q = quantized(&LinkImpairment {
            delay_ms: 2.6,
            rate_kbps: Some(5_432.0),
            loss: 0.0124,
            cut: false,
        });
        assert_eq!(q.delay_ms, 3.0);
        assert_eq!(q.rate_kbps, Some(5_400.0));
        assert!((q.loss - 0.01).abs() < 1e-12);
        assert_eq!(
            quantized(&LinkImpairment {
                rate_kbps: Some(3.0),
                ..LinkImpairment::NONE
            })
            .rate_kbps,
            Some(8.0)
        );
        let cut = quantized(&LinkImpairment {
            delay_ms: 9.0,
            loss: 0.4,
            rate_kbps: Some(100.0),
            cut: true,
        });
        assert_eq!(
            cut,
            LinkImpairment {
                cut: true,
                ..LinkImpairment::NONE
            }
        );
        // Small moves of a fading link render the same rules.
        let a = quantized(&LinkImpairment {
            loss: 0.0301,
            rate_kbps: Some(11_020.0),
            ..LinkImpairment::NONE
        });
        let b = quantized(&LinkImpairment {
            loss: 0.0296,
            rate_kbps: Some(10_980.0),
            ..LinkImpairment::NONE
        });
        assert_eq!(a, b);
    }

    fn peers() -> Vec<(usize, Ipv4Addr, LinkImpairment)> {
        vec![
            (
                1,
                Ipv4Addr::new(10, 0, 0, 3),
                LinkImpairment {
                    cut: true,
                    ..LinkImpairment::NONE
                },
            ),
            (
                2,
                Ipv4Addr::new(10, 0, 0, 4),
                LinkImpairment {
                    loss: 0.25,
                    rate_kbps: Some(512.0),
                    delay_ms: 4.0,
                    cut: false,
                },
            ),
            (3, Ipv4Addr::new(10, 0, 0, 5), LinkImpairment::NONE),
        ]
    }

    #[test]
    fn nft_tbf_rules_cut_drop_and_classify_per_peer() {
        let r = render(BackendKind::NftTbf, "eth0", &peers());
        assert!(r.nft.contains("table inet meshslam_radio_eth0 {"));
        assert!(
            r.nft
                .contains("oifname \"eth0\" ip daddr 10.0.0.3 counter drop")
        );
        assert!(
            r.nft
                .contains("iifname \"eth0\" ip saddr 10.0.0.3 counter drop")
        );
        assert!(
            r.nft
                .contains("ip daddr 10.0.0.4 numgen random mod 10000 < 2500 counter drop")
        );
        assert!(
            r.nft
                .contains("ip daddr 10.0.0.4 meta priority set 1:12 counter")
        );
        assert!(
            r.nft
                .contains("ip daddr 10.0.0.5 meta priority set 1:13 counter")
        );
        assert!(
            !r.nft.contains("saddr 10.0.0.4"),
            "only a cut drops ingress"
        );
        assert!(r.tc.contains("classid 1:12 htb rate 512kbit ceil 512kbit"));
        assert!(r.tc.contains("classid 1:13 htb rate 10gbit"));
        assert!(!r.tc.contains("netem"));
        assert!(r.tc.contains("parent 1:12 handle 12: pfifo limit 128"));
    }

    #[test]
    fn netem_rules_put_delay_and_loss_under_each_peer_class() {
        let r = render(BackendKind::Netem, "eth1", &peers());
        assert!(!r.nft.contains("numgen"), "netem does the loss");
        assert!(r.nft.contains("ip daddr 10.0.0.3 counter drop"));
        assert!(r.tc.contains("parent 1:12 handle 12: netem limit 10000 delay 4ms loss 25.0%"));
        assert!(r.tc.contains("parent 1:11 handle 11: netem limit 10000 delay 0ms loss 100.0%"));
        assert!(r.tc.contains("parent 1:13 handle 13: netem limit 10000 delay 0ms loss 0.0%"));
    }

    fn backend(kind: BackendKind) -> PairwiseBackend {
        let node = |ns: &str, ip: u8| PairNode {
            iface: NodeInterface {
                netns: Some(format!("meshslam-test-missing-{ns}")),
                dev: "eth0".into(),
            },
            ip: Ipv4Addr::new(10, 0, 0, ip),
        };
        PairwiseBackend::new(
            kind,
            BTreeMap::from([
                ("robot-1".to_owned(), node("a", 2)),
                ("robot-2".to_owned(), node("b", 3)),
            ]),
        )
        .unwrap()
    }

    #[test]
    fn targets_and_values_are_checked_before_any_command() {
        let b = backend(BackendKind::NftTbf);
        let err = b
            .apply(&Target::link("robot-1", "robot-9"), &LinkImpairment::NONE)
            .unwrap_err();
        assert!(matches!(err, ImpairError::UnknownTarget { .. }), "{err}");
        let err = b
            .apply(
                &Target::link("robot-1", "robot-2"),
                &LinkImpairment {
                    delay_ms: 5.0,
                    ..LinkImpairment::NONE
                },
            )
            .unwrap_err();
        assert!(matches!(err, ImpairError::Unsupported { .. }), "{err}");
        assert!(PairwiseBackend::new(BackendKind::Userspace, BTreeMap::new()).is_err());
        // A table naming an unmanaged node skips that pair; the namespaces here do not
        // exist, so applying fails per node and is reported, not panicked on.
        let out = b.apply_table(&[
            ("robot-1".into(), "robot-2".into(), LinkImpairment::NONE),
            ("robot-1".into(), "relay-1".into(), LinkImpairment::NONE),
        ]);
        assert_eq!(out.skipped_pairs, 1);
        assert_eq!(out.failed.len(), 2);
        assert!(out.changed.is_empty());
    }
}
