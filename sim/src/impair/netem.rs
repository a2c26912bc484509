//! `tc qdisc netem` on each node's interface (kernels with sch_netem).

use std::collections::BTreeMap;

use super::command::run_in;
use super::{
    BackendKind, Capabilities, ImpairError, Impairment, LinkImpairment, NodeInterface, Target,
};

/// Impairs each node's egress with one netem qdisc (delay, loss, rate; cut = 100 % loss).
/// Per-node only: a link is impaired by impairing both of its ends.
#[derive(Debug)]
pub struct NetemBackend {
    nodes: BTreeMap<String, NodeInterface>,
}

impl NetemBackend {
    pub fn new(nodes: BTreeMap<String, NodeInterface>) -> Self {
        Self { nodes }
    }

    fn interface(&self, target: &Target) -> Result<&NodeInterface, ImpairError> {
        super::node_interface(&self.nodes, BackendKind::Netem, target)
    }
}

/// The netem arguments for an impairment.
pub(crate) fn netem_args(imp: &LinkImpairment) -> Vec<String> {
    let loss_pct = if imp.cut { 100.0 } else { imp.loss * 100.0 };
    let mut args = vec![
        "netem".to_owned(),
        "limit".to_owned(),
        "10000".to_owned(),
        "delay".to_owned(),
        format!("{:.3}ms", imp.delay_ms),
        "loss".to_owned(),
        format!("{loss_pct:.4}%"),
    ];
    if let Some(r) = imp.rate_kbps
        && !imp.cut
        && r > 0.0
    {
        args.push("rate".to_owned());
        args.push(format!("{:.0}kbit", r.max(1.0)));
    }
    args
}

impl Impairment for NetemBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::Netem
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities {
            delay: true,
            rate: true,
            loss: true,
            cut: true,
            per_link: false,
            per_node: true,
        }
    }

    fn apply(&self, target: &Target, imp: &LinkImpairment) -> Result<(), ImpairError> {
        imp.validate()?;
        let iface = self.interface(target)?;
        let netem = netem_args(imp);
        let mut args: Vec<&str> = vec!["qdisc", "replace", "dev", &iface.dev, "root"];
        args.extend(netem.iter().map(String::as_str));
        run_in(iface.netns.as_deref(), "tc", &args, None)?;
        Ok(())
    }

    fn clear(&self, target: &Target) -> Result<(), ImpairError> {
        let iface = self.interface(target)?;
        delete_root_qdisc(iface)
    }
}

/// `tc qdisc del dev X root`, where "nothing to delete" is success.
pub(crate) fn delete_root_qdisc(iface: &NodeInterface) -> Result<(), ImpairError> {
    match run_in(
        iface.netns.as_deref(),
        "tc",
        &["qdisc", "del", "dev", &iface.dev, "root"],
        None,
    ) {
        Ok(_) => Ok(()),
        Err(e) if is_nothing_to_delete(e.stderr()) => Ok(()),
        Err(e) => Err(e.into()),
    }
}

fn is_nothing_to_delete(stderr: &str) -> bool {
    stderr.contains("handle of zero")
        || stderr.contains("No such file")
        || stderr.contains("Invalid handle")
}
