//! nftables random drop + `tc tbf` rate on each node's interface (kernels without netem).
//! Delay is not a kernel feature here: stack a [`super::Forwarder`] for it
//! ([`LinkImpairment::delay_only`]) and give this backend [`LinkImpairment::without_delay`].

use std::collections::BTreeMap;

use super::command::run_in;
use super::netem::delete_root_qdisc;
use super::{
    BackendKind, Capabilities, ImpairError, Impairment, LinkImpairment, NodeInterface, Target,
};

/// Loss and cut by nftables (one table per interface, replaced atomically), rate by tbf.
#[derive(Debug)]
pub struct NftTbfBackend {
    nodes: BTreeMap<String, NodeInterface>,
}

impl NftTbfBackend {
    pub fn new(nodes: BTreeMap<String, NodeInterface>) -> Self {
        Self { nodes }
    }

    fn interface(&self, target: &Target) -> Result<&NodeInterface, ImpairError> {
        super::node_interface(&self.nodes, BackendKind::NftTbf, target)
    }
}

/// The nftables table for one interface (names limited to `[A-Za-z0-9_]`).
pub(crate) fn table_name(dev: &str) -> String {
    table_for("meshslam_impair", dev)
}

/// `<prefix>_<dev>` with `dev` reduced to `[A-Za-z0-9_]` (an nftables table name).
pub(crate) fn table_for(prefix: &str, dev: &str) -> String {
    let clean: String = dev
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("{prefix}_{clean}")
}

/// Deletes the `inet` table `table` and the root qdisc of `iface` ("nothing there" is
/// success for both).
pub(crate) fn clear_table_and_root(iface: &NodeInterface, table: &str) -> Result<(), ImpairError> {
    if let Err(e) = run_in(
        iface.netns.as_deref(),
        "nft",
        &["delete", "table", "inet", table],
        None,
    ) && !e.stderr().contains("No such file")
    {
        return Err(e.into());
    }
    delete_root_qdisc(iface)
}

/// The nft script that (re)creates the interface's table: egress drop with probability
/// `loss` (granularity 1e-4), or everything in and out dropped when cut.
pub(crate) fn nft_script(dev: &str, imp: &LinkImpairment) -> String {
    let table = table_name(dev);
    let dev = dev.replace('"', "");
    let mut rules_out = String::new();
    let mut rules_in = String::new();
    if imp.cut {
        rules_out.push_str(&format!("  oifname \"{dev}\" counter drop\n"));
        rules_in.push_str(&format!("  iifname \"{dev}\" counter drop\n"));
    } else {
        let n = (imp.loss * 10_000.0).round() as u32;
        if n > 0 {
            rules_out.push_str(&format!(
                "  oifname \"{dev}\" numgen random mod 10000 < {n} counter drop\n"
            ));
        }
    }
    format!(
        "table inet {table}\ndelete table inet {table}\ntable inet {table} {{\n chain egress {{\n  type filter hook postrouting priority 0; policy accept;\n{rules_out} }}\n chain ingress {{\n  type filter hook prerouting priority 0; policy accept;\n{rules_in} }}\n}}\n"
    )
}

impl Impairment for NftTbfBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::NftTbf
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities {
            delay: false,
            rate: true,
            loss: true,
            cut: true,
            per_link: false,
            per_node: true,
        }
    }

    fn apply(&self, target: &Target, imp: &LinkImpairment) -> Result<(), ImpairError> {
        imp.validate()?;
        if imp.delay_ms > 0.0 {
            return Err(ImpairError::Unsupported {
                backend: BackendKind::NftTbf,
                what: "delay (stack a Forwarder with LinkImpairment::delay_only)",
            });
        }
        let iface = self.interface(target)?;
        let ns = iface.netns.as_deref();
        run_in(ns, "nft", &["-f", "-"], Some(&nft_script(&iface.dev, imp)))?;
        match imp.rate_kbps {
            Some(r) if !imp.cut && r > 0.0 => {
                let rate = format!("{:.0}kbit", r.max(8.0));
                // Burst: 10 ms at the rate, at least two full frames.
                let burst = format!("{:.0}", (r * 1000.0 / 8.0 / 100.0).max(3028.0));
                run_in(
                    ns,
                    "tc",
                    &[
                        "qdisc", "replace", "dev", &iface.dev, "root", "tbf", "rate", &rate,
                        "burst", &burst, "latency", "100ms",
                    ],
                    None,
                )?;
            }
            _ => delete_root_qdisc(iface)?,
        }
        Ok(())
    }

    fn clear(&self, target: &Target) -> Result<(), ImpairError> {
        let iface = self.interface(target)?;
        clear_table_and_root(iface, &table_name(&iface.dev))
    }
}
