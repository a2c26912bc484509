//! What this host can do for link impairment, found by trying it for real: a fresh network
//! namespace with a veth pair, a netem and a tbf qdisc on it, an nftables table in it.

use std::fmt;
use std::sync::atomic::{AtomicU32, Ordering};

use super::BackendKind;
use super::command::run_in;
use super::netns::Netns;

/// One probed capability.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Check {
    Available,
    /// Why not (the failing command and its stderr, or what is missing).
    Unavailable(String),
}

impl Check {
    pub fn is_available(&self) -> bool {
        matches!(self, Check::Available)
    }

    fn from_result<T, E: fmt::Display>(r: Result<T, E>) -> Self {
        match r {
            Ok(_) => Check::Available,
            Err(e) => Check::Unavailable(e.to_string()),
        }
    }

    fn reason(&self) -> Option<&str> {
        match self {
            Check::Available => None,
            Check::Unavailable(r) => Some(r),
        }
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Check::Available => f.write_str("yes"),
            Check::Unavailable(r) => write!(f, "no ({r})"),
        }
    }
}

/// The probe's findings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostProbe {
    /// CAP_NET_ADMIN in the effective set (root has it).
    pub net_admin: Check,
    pub ip: Check,
    pub tc: Check,
    pub nft: Check,
    /// A network namespace with a veth pair could be created.
    pub netns_veth: Check,
    /// `tc qdisc add ... netem` worked on that veth (kernel has sch_netem).
    pub netem: Check,
    /// `tc qdisc add ... tbf` worked on that veth.
    pub tbf: Check,
    /// `tc qdisc add ... htb` worked on that veth (the per-pair backend's classes).
    pub htb: Check,
    /// An nftables `numgen random` drop rule could be loaded in that namespace.
    pub nft_drop: Check,
}

impl HostProbe {
    /// `Ok` when `kind` can run here, else the reason.
    pub fn supports(&self, kind: BackendKind) -> Result<(), String> {
        let needs: &[(&str, &Check)] = match kind {
            BackendKind::Userspace => &[],
            BackendKind::Netem => &[
                ("CAP_NET_ADMIN", &self.net_admin),
                ("tc", &self.tc),
                ("netns/veth", &self.netns_veth),
                ("sch_netem", &self.netem),
            ],
            BackendKind::NftTbf => &[
                ("CAP_NET_ADMIN", &self.net_admin),
                ("tc", &self.tc),
                ("nft", &self.nft),
                ("netns/veth", &self.netns_veth),
                ("tbf", &self.tbf),
                ("nft drop", &self.nft_drop),
            ],
        };
        match needs.iter().find(|(_, c)| !c.is_available()) {
            None => Ok(()),
            Some((what, c)) => Err(format!("{what}: {}", c.reason().unwrap_or_default())),
        }
    }

    /// The kernel backend to use for container links: netem if possible, else nft+tbf.
    pub fn best_kernel_backend(&self) -> Option<BackendKind> {
        [BackendKind::Netem, BackendKind::NftTbf]
            .into_iter()
            .find(|k| self.supports(*k).is_ok())
    }

    /// `Ok` when [`super::PairwiseBackend`] can run here with `kind` (its mechanisms plus
    /// HTB classes and nftables, which it uses for cuts with netem too), else the reason.
    pub fn supports_per_pair(&self, kind: BackendKind) -> Result<(), String> {
        if kind == BackendKind::Userspace {
            return Err("the userspace forwarder is not a per-pair kernel backend".to_owned());
        }
        self.supports(kind)?;
        for (what, c) in [
            ("htb", &self.htb),
            ("nft", &self.nft),
            ("nft drop", &self.nft_drop),
        ] {
            if let Some(r) = c.reason() {
                return Err(format!("{what}: {r}"));
            }
        }
        Ok(())
    }

    /// The per-pair kernel backend to use: netem if possible, else nft+tbf.
    pub fn best_per_pair_backend(&self) -> Option<BackendKind> {
        [BackendKind::Netem, BackendKind::NftTbf]
            .into_iter()
            .find(|k| self.supports_per_pair(*k).is_ok())
    }
}

impl fmt::Display for HostProbe {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "CAP_NET_ADMIN: {}", self.net_admin)?;
        writeln!(f, "ip:            {}", self.ip)?;
        writeln!(f, "tc:            {}", self.tc)?;
        writeln!(f, "nft:           {}", self.nft)?;
        writeln!(f, "netns + veth:  {}", self.netns_veth)?;
        writeln!(f, "netem qdisc:   {}", self.netem)?;
        writeln!(f, "tbf qdisc:     {}", self.tbf)?;
        writeln!(f, "htb qdisc:     {}", self.htb)?;
        write!(f, "nft drop:      {}", self.nft_drop)
    }
}

/// Whether CAP_NET_ADMIN (bit 12) is in this process's effective capabilities.
fn net_admin() -> Check {
    let status = match std::fs::read_to_string("/proc/self/status") {
        Ok(s) => s,
        Err(e) => return Check::Unavailable(format!("cannot read /proc/self/status: {e}")),
    };
    let cap_eff = status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|v| u64::from_str_radix(v.trim(), 16).ok());
    match cap_eff {
        Some(bits) if bits & (1 << 12) != 0 => Check::Available,
        Some(_) => Check::Unavailable("not root and no CAP_NET_ADMIN".to_owned()),
        None => Check::Unavailable("no CapEff line in /proc/self/status".to_owned()),
    }
}

fn tool(program: &str, version_arg: &str) -> Check {
    Check::from_result(run_in(None, program, &[version_arg], None))
}

static PROBE_COUNTER: AtomicU32 = AtomicU32::new(0);

/// Probes the host. Takes well under a second; creates and deletes one namespace.
pub fn probe() -> HostProbe {
    let unavailable = |why: &str| Check::Unavailable(why.to_owned());
    let mut p = HostProbe {
        net_admin: net_admin(),
        ip: tool("ip", "-V"),
        tc: tool("tc", "-V"),
        nft: tool("nft", "--version"),
        netns_veth: unavailable("not tried"),
        netem: unavailable("not tried"),
        tbf: unavailable("not tried"),
        htb: unavailable("not tried"),
        nft_drop: unavailable("not tried"),
    };
    if let Some(r) = p.net_admin.reason().or(p.ip.reason()) {
        p.netns_veth = Check::Unavailable(r.to_owned());
        return p;
    }
    let name = format!(
        "meshslam-probe-{}-{}",
        std::process::id(),
        PROBE_COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    let ns = match Netns::create(name) {
        Ok(ns) => ns,
        Err(e) => {
            p.netns_veth = Check::Unavailable(e.to_string());
            return p;
        }
    };
    p.netns_veth = Check::from_result(
        ns.run(
            "ip",
            &["link", "add", "pr0", "type", "veth", "peer", "name", "pr1"],
        )
        .and_then(|_| ns.run("ip", &["link", "set", "pr0", "up"])),
    );
    if !p.netns_veth.is_available() {
        return p;
    }
    if p.tc.is_available() {
        p.netem = Check::from_result(ns.run(
            "tc",
            &[
                "qdisc", "add", "dev", "pr0", "root", "netem", "delay", "1ms",
            ],
        ));
        let _ = ns.run("tc", &["qdisc", "del", "dev", "pr0", "root"]);
        p.tbf = Check::from_result(ns.run(
            "tc",
            &[
                "qdisc", "add", "dev", "pr0", "root", "tbf", "rate", "1mbit", "burst", "4kb",
                "latency", "50ms",
            ],
        ));
        let _ = ns.run("tc", &["qdisc", "del", "dev", "pr0", "root"]);
        p.htb = Check::from_result(ns.run(
            "tc",
            &[
                "qdisc", "add", "dev", "pr0", "root", "handle", "1:", "htb", "default", "1",
            ],
        ));
    } else {
        p.netem = p.tc.clone();
        p.tbf = p.tc.clone();
        p.htb = p.tc.clone();
    }
    p.nft_drop = if p.nft.is_available() {
        Check::from_result(run_in(
            Some(ns.name()),
            "nft",
            &["-f", "-"],
            Some(
                "table inet meshslam_probe {\n chain egress {\n  type filter hook postrouting priority 0; policy accept;\n  oifname \"pr0\" numgen random mod 10000 < 1 drop\n }\n}\n",
            ),
        ))
    } else {
        p.nft.clone()
    };
    p
}
