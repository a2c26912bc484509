//! Link impairment: delay, rate, loss and cut/heal on the mesh's links, behind one trait,
//! with backends chosen by probing the host (see docs/radio.md):
//! - [`Forwarder`]: a userspace TCP/UDP proxy on 127.0.0.1 (rootless; the default for
//!   in-process missions and tests);
//! - [`NetemBackend`]: `tc qdisc netem` on a node's interface where the kernel has sch_netem;
//! - [`NftTbfBackend`]: nftables random drop + `tc tbf` rate where it lacks netem, with the
//!   delay left to a [`Forwarder`] (see [`LinkImpairment::without_delay`]);
//! - [`PairwiseBackend`]: either kernel mechanism per pair of nodes (each peer by its
//!   address), what the radio model's link table needs; [`feed`] is that table as a file
//!   and [`follow`] the host process that applies it to a compose mission's containers.

mod command;
pub mod feed;
pub mod follow;
mod forwarder;
mod netem;
mod netns;
mod nft_tbf;
mod pairwise;
mod probe;

use serde::{Deserialize, Serialize};

pub use command::{CommandError, run_in};
pub use forwarder::{CutMode, Forwarder, ForwarderConfig, LinkStats, ProxyLink, Transport};
pub use netem::NetemBackend;
pub use netns::Netns;
pub use nft_tbf::NftTbfBackend;
pub use pairwise::{PairNode, PairwiseBackend, TableApplied, quantized, radio_table_name};
pub use probe::{Check, HostProbe, probe};

use crate::radio::Link;

/// What to do to a link's traffic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkImpairment {
    /// One-way delay added to every packet / byte, ms.
    pub delay_ms: f64,
    /// Rate limit, kbit/s (`None` = unlimited).
    pub rate_kbps: Option<f64>,
    /// Loss ratio 0..=1.
    pub loss: f64,
    /// Nothing gets through (the link is down).
    pub cut: bool,
}

impl LinkImpairment {
    /// No impairment at all.
    pub const NONE: Self = Self {
        delay_ms: 0.0,
        rate_kbps: None,
        loss: 0.0,
        cut: false,
    };

    /// What the radio model says of a link.
    pub fn from_link(link: &Link) -> Self {
        Self {
            delay_ms: link.latency_ms,
            rate_kbps: link.up.then_some(link.rate_kbps),
            loss: link.loss,
            cut: !link.up,
        }
    }

    /// The same without the delay (for a backend that cannot delay).
    pub fn without_delay(self) -> Self {
        Self {
            delay_ms: 0.0,
            ..self
        }
    }

    /// Only the delay (for the forwarder stacked under such a backend).
    pub fn delay_only(self) -> Self {
        Self {
            delay_ms: self.delay_ms,
            ..Self::NONE
        }
    }

    pub(crate) fn validate(&self) -> Result<(), ImpairError> {
        if !(self.delay_ms.is_finite() && self.delay_ms >= 0.0) {
            return Err(ImpairError::Invalid("delay_ms must be finite and >= 0"));
        }
        if let Some(r) = self.rate_kbps
            && !(r.is_finite() && r >= 0.0)
        {
            return Err(ImpairError::Invalid("rate_kbps must be finite and >= 0"));
        }
        if !(0.0..=1.0).contains(&self.loss) {
            return Err(ImpairError::Invalid("loss must be in 0..=1"));
        }
        Ok(())
    }
}

/// What an impairment applies to: one link (either order), or every link of one node.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Target {
    Link { a: String, b: String },
    Node(String),
}

impl Target {
    pub fn link(a: impl Into<String>, b: impl Into<String>) -> Self {
        Self::Link {
            a: a.into(),
            b: b.into(),
        }
    }

    pub fn node(n: impl Into<String>) -> Self {
        Self::Node(n.into())
    }
}

/// Where a node's mesh traffic leaves it: an interface, optionally inside a named network
/// namespace (`ip netns`; a container's namespace can be linked into /var/run/netns).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeInterface {
    pub netns: Option<String>,
    pub dev: String,
}

/// The backends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum BackendKind {
    Userspace,
    Netem,
    NftTbf,
}

/// What a backend can do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capabilities {
    pub delay: bool,
    pub rate: bool,
    pub loss: bool,
    pub cut: bool,
    pub per_link: bool,
    pub per_node: bool,
}

/// Errors of the impairment backends.
#[derive(Debug, thiserror::Error)]
pub enum ImpairError {
    #[error("invalid impairment: {0}")]
    Invalid(&'static str),
    #[error("{backend:?} backend: unknown {target:?}")]
    UnknownTarget {
        backend: BackendKind,
        target: Target,
    },
    #[error("{backend:?} backend cannot do {what}")]
    Unsupported {
        backend: BackendKind,
        what: &'static str,
    },
    #[error(transparent)]
    Command(#[from] CommandError),
    #[error("forwarder: {context}: {source}")]
    Io {
        context: String,
        source: std::io::Error,
    },
}

/// One impairment backend. Calls are cheap and synchronous for the forwarder; the kernel
/// backends run `tc`/`nft` (a few ms each; call them off the async threads).
pub trait Impairment: Send + Sync + std::fmt::Debug {
    fn kind(&self) -> BackendKind;
    fn capabilities(&self) -> Capabilities;
    /// Sets the impairment of `target` (replacing what was set before; cut and heal are
    /// `cut: true` / `cut: false`).
    fn apply(&self, target: &Target, impairment: &LinkImpairment) -> Result<(), ImpairError>;
    /// Removes every impairment of `target`.
    fn clear(&self, target: &Target) -> Result<(), ImpairError>;
}

/// The interface of a per-node kernel backend's target: a known node, never a link (the
/// kernel backends impair a node's interface; a link is impaired through both its ends).
fn node_interface<'a>(
    nodes: &'a std::collections::BTreeMap<String, NodeInterface>,
    backend: BackendKind,
    target: &Target,
) -> Result<&'a NodeInterface, ImpairError> {
    match target {
        Target::Node(n) => nodes.get(n).ok_or_else(|| ImpairError::UnknownTarget {
            backend,
            target: target.clone(),
        }),
        Target::Link { .. } => Err(ImpairError::Unsupported {
            backend,
            what: "per-link targets (impair each end's interface)",
        }),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;
    use crate::radio::{OpenSpace, RadioConfig, RadioModel};

    #[test]
    fn impairment_from_radio_link() {
        let mut m = RadioModel::new(RadioConfig::default(), 0).unwrap();
        let t = m
            .tick(&OpenSpace, &[[0.0, 0.0], [30.0, 0.0], [900.0, 0.0]])
            .unwrap();
        let near = LinkImpairment::from_link(t.get(0, 1).unwrap());
        assert!(!near.cut && near.rate_kbps.unwrap() > 0.0 && near.delay_ms > 2.0);
        near.validate().unwrap();
        let far = LinkImpairment::from_link(t.get(0, 2).unwrap());
        assert!(far.cut && far.rate_kbps.is_none());
        assert_eq!(near.without_delay().delay_ms, 0.0);
        assert_eq!(near.without_delay().loss, near.loss);
        assert_eq!(near.delay_only().rate_kbps, None);
        assert!(
            LinkImpairment {
                loss: 1.5,
                ..LinkImpairment::NONE
            }
            .validate()
            .is_err()
        );
    }
}
