//! The mesh settings every meshslam node shares (agents, relays, the console, the simulator),
//! and their translation into a Zenoh 1.10 configuration.
//!
//! The topology rules behind the defaults are in `docs/mesh.md`; in short:
//! - Zenoh peers never forward for each other; routers forward between *different* south
//!   regions and for clients. So every robot is a peer in a region of its own
//!   (`robot-<id>`), and every router (a relay, or a robot that carries one) declares one
//!   south subregion per robot region it may meet, plus a catch-all subregion for anything
//!   else. Two robots then reach each other through any router between them, whether or
//!   not they also hear each other directly.
//! - Only one side of a link dials (`connect`); the other only listens (zenoh issue #2806:
//!   when both sides dial each other, a split can stay unhealed).
//! - Multicast scouting is off by default: a SAR mesh is set up with explicit endpoints, and
//!   multicast over a lossy multi-hop radio mesh floods every link and (in containers and
//!   CI) leaks between unrelated runs on the same host.
//! - Secure mode (`[mesh.tls]`, see [`tls`] and [`acl`]): TLS with mutual authentication on
//!   every link, nothing but `tls/` endpoints, and access-control rules by certificate
//!   common name. See docs/security.md.

pub mod acl;
pub mod tls;

use std::str::FromStr;

use serde::{Deserialize, Serialize};
use zenoh::config::{EndPoint, WhatAmI};

use crate::error::{ConfigError, RunError};
pub use tls::{AccessConfig, TlsConfig};

/// Default number of robot regions a router relays between (`robot-1` ..= `robot-32`).
pub const DEFAULT_ROBOT_REGIONS: u16 = 32;

/// Bounds of `mesh.tcp_send_buffer_bytes`.
const TCP_SEND_BUFFER_BYTES: std::ops::RangeInclusive<u32> = 2048..=(16 << 20);

/// Zenoh region names are non-empty UTF-8 strings of at most 32 bytes.
const MAX_REGION_NAME_BYTES: usize = 32;

/// The region name a robot uses by default: one region per robot.
pub fn robot_region_name(robot_id: u16) -> String {
    format!("robot-{robot_id}")
}

/// The default south regions of a router: `robot-1` ..= `robot-32`.
pub fn default_south_regions() -> Vec<String> {
    (1..=DEFAULT_ROBOT_REGIONS).map(robot_region_name).collect()
}

/// Mesh settings of one node (the `[mesh]` table of agent and relay config files).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeshConfig {
    /// Endpoints this node listens on, e.g. `tcp/0.0.0.0:7447`. Empty: dial only (nobody can
    /// open a link to this node).
    pub listen: Vec<String>,
    /// Endpoints this node dials. Let only one side of each link dial.
    pub connect: Vec<String>,
    /// Start-up fails (exit code 2) unless every `connect` endpoint is reached within this
    /// time. 0 means: do not wait, keep dialling in the background. Either way, a link
    /// that drops later is re-dialled (Zenoh's retry: 1 s, doubling up to 4 s between attempts).
    pub connect_timeout_ms: u64,
    /// Zenoh link lease: a neighbour that stays silent this long is declared gone (its
    /// liveliness tokens are deleted). Four keep-alives are sent per lease.
    pub lease_ms: u64,
    /// UDP multicast scouting (off by default, see the module docs).
    pub multicast_scouting: bool,
    /// Gossip scouting: neighbours tell each other about more nodes to connect to.
    pub gossip_scouting: bool,
    /// This node's region name. Agents default to `robot-<id>`, relays to `relay-<id>`.
    pub region_name: Option<String>,
    /// Routers only: the peer regions this node relays between (one south subregion each).
    /// Peers of any other region, and clients, share one catch-all subregion.
    /// Default: `robot-1` ..= `robot-32`.
    pub south_regions: Vec<String>,
    /// SO_SNDBUF of this node's TCP and TLS links, in bytes (Linux doubles it). A small send
    /// buffer keeps what a slow radio link cannot carry yet in Zenoh's priority queues,
    /// where a command overtakes sub-map chunks, instead of in the kernel's first-in,
    /// first-out socket buffer (which autotunes to megabytes). It also caps a link's
    /// throughput at about twice this per round trip. Absent (the default): the kernel's
    /// autotuning. On the serial-radio e2e it did not change the teleop tail, which is
    /// the link's retransmissions (docs/benchmarks.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tcp_send_buffer_bytes: Option<u32>,
    /// Secure mode: this node's certificate and the mission CA. Absent: plain TCP (a lab
    /// or a closed network only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tls: Option<TlsConfig>,
    /// Secure mode: the mission's nodes, for the access-control rules.
    pub access: AccessConfig,
}

impl Default for MeshConfig {
    fn default() -> Self {
        Self {
            listen: Vec::new(),
            connect: Vec::new(),
            connect_timeout_ms: 5_000,
            lease_ms: 3_000,
            multicast_scouting: false,
            gossip_scouting: true,
            region_name: None,
            south_regions: default_south_regions(),
            tcp_send_buffer_bytes: None,
            tls: None,
            access: AccessConfig::default(),
        }
    }
}

/// Session mode of a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshMode {
    /// A robot that carries no relay.
    Peer,
    /// A relay, or a robot that carries one.
    Router,
    /// A node that only ever talks through one router (console, observers, test clients).
    Client,
}

impl MeshMode {
    fn whatami(self) -> WhatAmI {
        match self {
            MeshMode::Peer => WhatAmI::Peer,
            MeshMode::Router => WhatAmI::Router,
            MeshMode::Client => WhatAmI::Client,
        }
    }
}

impl MeshConfig {
    /// Checks every value; errors name the key (`<prefix>.<field>`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        for (field, list) in [("listen", &self.listen), ("connect", &self.connect)] {
            for (i, endpoint) in list.iter().enumerate() {
                if let Err(err) = EndPoint::from_str(endpoint) {
                    return Err(ConfigError::invalid(
                        format!("{prefix}.{field}[{i}]"),
                        format!(
                            "{endpoint:?} is not a Zenoh endpoint (e.g. tcp/10.0.0.1:7447): {err}"
                        ),
                    ));
                }
            }
        }
        if self.lease_ms < 100 || self.lease_ms > 600_000 {
            return Err(ConfigError::invalid(
                format!("{prefix}.lease_ms"),
                format!("{} is outside 100 ..= 600000", self.lease_ms),
            ));
        }
        if self.connect_timeout_ms > 600_000 {
            return Err(ConfigError::invalid(
                format!("{prefix}.connect_timeout_ms"),
                format!("{} is above 600000", self.connect_timeout_ms),
            ));
        }
        if let Some(bytes) = self.tcp_send_buffer_bytes
            && !TCP_SEND_BUFFER_BYTES.contains(&bytes)
        {
            return Err(ConfigError::invalid(
                format!("{prefix}.tcp_send_buffer_bytes"),
                format!(
                    "{bytes} is outside {} ..= {} (leave it out for the kernel's autotuning)",
                    TCP_SEND_BUFFER_BYTES.start(),
                    TCP_SEND_BUFFER_BYTES.end()
                ),
            ));
        }
        if let Some(name) = &self.region_name {
            check_region_name(name).map_err(|why| {
                ConfigError::invalid(format!("{prefix}.region_name"), format!("{name:?} {why}"))
            })?;
        }
        for (i, name) in self.south_regions.iter().enumerate() {
            check_region_name(name).map_err(|why| {
                ConfigError::invalid(
                    format!("{prefix}.south_regions[{i}]"),
                    format!("{name:?} {why}"),
                )
            })?;
        }
        if let Some(tls) = &self.tls {
            self.validate_secure(prefix, tls)?;
        }
        Ok(())
    }

    /// Secure mode: `tls/` endpoints only, no multicast scouting, usable files and rules.
    fn validate_secure(&self, prefix: &str, tls: &TlsConfig) -> Result<(), ConfigError> {
        for (field, list) in [("listen", &self.listen), ("connect", &self.connect)] {
            for (i, endpoint) in list.iter().enumerate() {
                if !endpoint.starts_with("tls/") {
                    return Err(ConfigError::invalid(
                        format!("{prefix}.{field}[{i}]"),
                        format!(
                            "{endpoint:?}: secure mode ({prefix}.tls) allows only tls/ endpoints \
                             (e.g. tls/10.0.0.1:7447)"
                        ),
                    ));
                }
            }
        }
        if self.multicast_scouting {
            return Err(ConfigError::invalid(
                format!("{prefix}.multicast_scouting"),
                format!(
                    "must be false in secure mode ({prefix}.tls): multicast scouting is neither \
                     encrypted nor authenticated"
                ),
            ));
        }
        self.access.validate(&format!("{prefix}.access"))?;
        tls.validate(&format!("{prefix}.tls"))
    }

    /// The Zenoh configuration of a node in `mode`, whose region is `region_name` unless the
    /// config sets one.
    pub fn zenoh_config(
        &self,
        mode: MeshMode,
        default_region_name: &str,
    ) -> Result<zenoh::Config, ConfigError> {
        let region_name = self.region_name.as_deref().unwrap_or(default_region_name);
        check_region_name(region_name).map_err(|why| {
            ConfigError::invalid("mesh.region_name", format!("{region_name:?} {why}"))
        })?;
        let mut entries: Vec<(&str, serde_json::Value)> = vec![
            ("mode", serde_json::json!(mode.whatami().to_str())),
            ("listen/endpoints", serde_json::json!(self.listen)),
            ("connect/endpoints", serde_json::json!(self.connect)),
            (
                "scouting/multicast/enabled",
                serde_json::json!(self.multicast_scouting),
            ),
            (
                "scouting/gossip/enabled",
                serde_json::json!(self.gossip_scouting),
            ),
            // Two peers that learn of each other both dial unless one of them defers
            // (zenoh #2806): let only the greater ZID dial.
            (
                "scouting/gossip/autoconnect_strategy",
                serde_json::json!({"peer": {"to_router": "always", "to_peer": "greater-zid"}}),
            ),
            ("transport/link/tx/lease", serde_json::json!(self.lease_ms)),
            ("transport/link/tx/keep_alive", serde_json::json!(4)),
            ("region_name", serde_json::json!(region_name)),
        ];
        if let Some(bytes) = self.tcp_send_buffer_bytes {
            entries.push(("transport/link/tcp/so_sndbuf", serde_json::json!(bytes)));
            entries.push(("transport/link/tls/so_sndbuf", serde_json::json!(bytes)));
        }
        if self.connect_timeout_ms > 0 {
            entries.push((
                "connect/timeout_ms",
                serde_json::json!(self.connect_timeout_ms),
            ));
            entries.push(("connect/exit_on_failure", serde_json::json!(true)));
        } else {
            // Zenoh reads timeout 0 as "try once, never retry"; an infinite timeout without
            // exit-on-failure is what spawns a background connector that keeps dialling.
            entries.push(("connect/timeout_ms", serde_json::json!(-1)));
            entries.push(("connect/exit_on_failure", serde_json::json!(false)));
        }
        // Secure mode: one entry per leaf key (Zenoh inserts leaves more reliably than
        // whole objects, see the gateway note below).
        let mut secure: Vec<(String, serde_json::Value)> = Vec::new();
        if let Some(tls) = &self.tls {
            warn_on_identity_mismatch(tls, default_region_name);
            let objects = [
                ("transport/link/tls", tls.zenoh_tls()),
                ("access_control", acl::access_control(&self.access)),
            ];
            for (prefix, object) in objects {
                if let serde_json::Value::Object(map) = object {
                    for (k, v) in map {
                        secure.push((format!("{prefix}/{k}"), v));
                    }
                }
            }
            // Zenoh itself refuses every other link protocol, whatever gossip suggests.
            secure.push((
                "transport/link/protocols".to_owned(),
                serde_json::json!(["tls"]),
            ));
            secure.push((
                "scouting/multicast/enabled".to_owned(),
                serde_json::json!(false),
            ));
        }
        if mode == MeshMode::Router {
            let mut south: Vec<serde_json::Value> = self
                .south_regions
                .iter()
                .map(|name| {
                    serde_json::json!({"filters": [{"modes": ["peer"], "region_names": [name]}]})
                })
                .collect();
            // Catch-all: peers of unknown regions or without a region name, and clients.
            // Without it they would land in the north region, which Zenoh rejects for peers
            // and clients of a router with a custom gateway. Routers match no subregion:
            // they stay north and route among themselves (link state).
            south.push(serde_json::json!({"filters": [{"modes": ["peer", "client"]}]}));
            // Inserted as the whole `gateway` object: zenoh 1.10.2 cannot insert at
            // `gateway/south` (an untagged enum) and answers "unknown key".
            entries.push(("gateway", serde_json::json!({ "south": south })));
        }
        let mut config = zenoh::Config::default();
        let entries = entries
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v))
            .chain(secure);
        for (key, value) in entries {
            config
                .insert_json5(&key, &value.to_string())
                .map_err(|err| {
                    ConfigError::invalid(
                        format!("zenoh:{key}"),
                        format!("rejected value {value}: {err}"),
                    )
                })?;
        }
        Ok(config)
    }
}

/// Opens this node's Zenoh session. Fails with [`RunError::Open`] (exit code 2) when a
/// listen endpoint cannot be bound or a `connect` endpoint is not reached in time.
pub async fn open_session(
    mesh: &MeshConfig,
    mode: MeshMode,
    default_region_name: &str,
) -> Result<zenoh::Session, RunError> {
    let config = mesh.zenoh_config(mode, default_region_name)?;
    open_with_config(mesh, config).await
}

/// Like [`open_session`] with a configuration the caller has extended.
pub async fn open_with_config(
    mesh: &MeshConfig,
    config: zenoh::Config,
) -> Result<zenoh::Session, RunError> {
    let open_error = |reason: String| RunError::Open {
        listen: mesh.listen.clone(),
        connect: mesh.connect.clone(),
        reason,
    };
    // Zenoh enforces `connect_timeout_ms` itself; this outer bound only guards against a
    // hang inside the open handshake.
    let guard = std::time::Duration::from_millis(mesh.connect_timeout_ms + 10_000);
    match tokio::time::timeout(guard, zenoh::open(config)).await {
        Ok(Ok(session)) => Ok(session),
        Ok(Err(err)) => Err(open_error(err.to_string())),
        Err(_) => Err(open_error(format!(
            "no answer within {} ms",
            guard.as_millis()
        ))),
    }
}

/// A robot or relay whose certificate names another node is treated as that node by every
/// neighbour's access rules: say so (the node's default region name is its wire name).
fn warn_on_identity_mismatch(tls: &TlsConfig, node_name: &str) {
    if !(node_name.starts_with("robot-") || node_name.starts_with("relay-")) {
        return;
    }
    match crate::pki::cert_common_name(&tls.cert) {
        Ok(cn) if cn != node_name => tracing::warn!(
            certificate = %tls.cert.display(),
            %cn,
            node = node_name,
            "this node's certificate names another node: the mesh's access rules treat it as {cn}"
        ),
        Ok(_) => {}
        Err(err) => tracing::warn!(%err, "cannot read this node's certificate name"),
    }
}

fn check_region_name(name: &str) -> Result<(), &'static str> {
    if name.is_empty() {
        Err("is empty")
    } else if name.len() > MAX_REGION_NAME_BYTES {
        Err("is longer than 32 bytes")
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_translates_for_every_mode() {
        let mesh = MeshConfig {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..MeshConfig::default()
        };
        mesh.validate("mesh").unwrap();
        for mode in [MeshMode::Peer, MeshMode::Router, MeshMode::Client] {
            let config = mesh.zenoh_config(mode, "robot-1").unwrap();
            assert_eq!(config.get_json("region_name").unwrap(), "\"robot-1\"");
            assert_eq!(
                config.get_json("scouting/multicast/enabled").unwrap(),
                "false"
            );
        }
    }

    #[test]
    fn router_gets_one_subregion_per_robot_region_plus_catch_all() {
        let mesh = MeshConfig {
            south_regions: vec!["robot-1".into(), "robot-2".into()],
            ..MeshConfig::default()
        };
        let config = mesh.zenoh_config(MeshMode::Router, "relay-1").unwrap();
        let south: serde_json::Value =
            serde_json::from_str(&config.get_json("gateway").unwrap()).unwrap();
        let south = south["south"].as_array().unwrap();
        assert_eq!(south.len(), 3);
        assert_eq!(south[1]["filters"][0]["region_names"][0], "robot-2");
    }

    #[test]
    fn bad_endpoint_names_the_key() {
        let mesh = MeshConfig {
            connect: vec!["tcp/127.0.0.1:7447".into(), "nonsense".into()],
            ..MeshConfig::default()
        };
        let err = mesh.validate("mesh").unwrap_err().to_string();
        assert!(err.contains("mesh.connect[1]"), "{err}");
    }

    /// A CA and a robot-3 certificate in a temp dir; `[mesh.tls]` for them.
    fn secure(dir: &std::path::Path) -> TlsConfig {
        use crate::pki::{CaOptions, Identity, IssueOptions, init_ca, issue};
        let now = std::time::SystemTime::now();
        let ca = init_ca(dir, &CaOptions::default(), now).unwrap();
        let w = issue(dir, dir, &Identity::Robot(3), &IssueOptions::default(), now).unwrap();
        TlsConfig {
            ca: ca.cert,
            cert: w.cert,
            key: w.key,
            verify_name_on_connect: false,
        }
    }

    #[test]
    fn secure_mode_translates_to_mtls_tls_only_and_acl() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = MeshConfig {
            listen: vec!["tls/0.0.0.0:7447".into()],
            connect: vec!["tls/10.0.0.1:7447".into()],
            tls: Some(secure(dir.path())),
            ..MeshConfig::default()
        };
        mesh.validate("mesh").unwrap();
        let config = mesh.zenoh_config(MeshMode::Peer, "robot-3").unwrap();
        let tls: serde_json::Value =
            serde_json::from_str(&config.get_json("transport/link/tls").unwrap()).unwrap();
        assert_eq!(tls["enable_mtls"], true);
        assert!(
            tls["listen_certificate"]
                .as_str()
                .unwrap()
                .ends_with("robot-3.crt")
        );
        assert!(
            tls["connect_private_key"]
                .as_str()
                .unwrap()
                .ends_with("robot-3.key")
        );
        assert_eq!(
            config.get_json("transport/link/protocols").unwrap(),
            "[\"tls\"]"
        );
        let acl: serde_json::Value =
            serde_json::from_str(&config.get_json("access_control").unwrap()).unwrap();
        assert_eq!(acl["enabled"], true);
        assert_eq!(acl["default_permission"], "deny");
        let subjects = acl["subjects"].as_array().unwrap();
        assert!(subjects.iter().any(|s| s["id"] == "robot-3"));
        let rules = acl["rules"].as_array().unwrap();
        let own = rules.iter().find(|r| r["id"] == "robot-3-publish").unwrap();
        assert_eq!(own["key_exprs"][0], "meshslam/*/robot/3/**");
        let deny = rules
            .iter()
            .find(|r| r["id"] == "robots-never-command")
            .unwrap();
        assert_eq!(deny["permission"], "deny");
        assert_eq!(deny["key_exprs"][0], "meshslam/*/robot/*/cmd");
        // Without [mesh.tls] there are no rules and TCP stays allowed.
        let plain = MeshConfig::default()
            .zenoh_config(MeshMode::Peer, "robot-3")
            .unwrap();
        assert!(
            !plain
                .get_json("access_control/enabled")
                .unwrap()
                .contains("true")
        );
    }

    #[test]
    fn secure_mode_refuses_tcp_multicast_and_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let tls = secure(dir.path());
        let base = MeshConfig {
            connect: vec!["tls/10.0.0.1:7447".into()],
            tls: Some(tls.clone()),
            ..MeshConfig::default()
        };
        let err_of = |m: &MeshConfig| m.validate("mesh").unwrap_err().to_string();
        let tcp = MeshConfig {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..base.clone()
        };
        assert!(err_of(&tcp).contains("mesh.listen[0]") && err_of(&tcp).contains("tls/"));
        let multicast = MeshConfig {
            multicast_scouting: true,
            ..base.clone()
        };
        assert!(err_of(&multicast).contains("mesh.multicast_scouting"));
        let missing = MeshConfig {
            tls: Some(TlsConfig {
                key: dir.path().join("nope.key"),
                ..tls.clone()
            }),
            ..base.clone()
        };
        assert!(
            err_of(&missing).contains("mesh.tls.key"),
            "{}",
            err_of(&missing)
        );
        let empty = MeshConfig {
            tls: Some(TlsConfig {
                ca: std::path::PathBuf::new(),
                ..tls.clone()
            }),
            ..base.clone()
        };
        assert!(err_of(&empty).contains("mesh.tls.ca"), "{}", err_of(&empty));
        // The CA given as the node certificate's CA must be the one that signed it.
        let other = tempfile::tempdir().unwrap();
        let foreign = secure(other.path());
        let wrong_ca = MeshConfig {
            tls: Some(TlsConfig {
                ca: foreign.ca,
                ..tls.clone()
            }),
            ..base.clone()
        };
        assert!(
            err_of(&wrong_ca).contains("not issued by"),
            "{}",
            err_of(&wrong_ca)
        );
        let swapped = MeshConfig {
            tls: Some(TlsConfig {
                cert: tls.key.clone(),
                ..tls.clone()
            }),
            ..base.clone()
        };
        assert!(
            err_of(&swapped).contains("mesh.tls.cert"),
            "{}",
            err_of(&swapped)
        );
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt as _;
            std::fs::set_permissions(&tls.key, std::fs::Permissions::from_mode(0o644)).unwrap();
            assert!(err_of(&base).contains("chmod 600"), "{}", err_of(&base));
        }
        let bad_access = MeshConfig {
            access: AccessConfig {
                router_robots: vec![99],
                ..AccessConfig::default()
            },
            ..base.clone()
        };
        assert!(err_of(&bad_access).contains("mesh.access.router_robots[0]"));
    }

    #[test]
    fn tcp_send_buffer_goes_to_tcp_and_tls_links_and_is_checked() {
        let mesh = MeshConfig {
            tcp_send_buffer_bytes: Some(8192),
            ..MeshConfig::default()
        };
        mesh.validate("mesh").unwrap();
        let config = mesh.zenoh_config(MeshMode::Router, "relay-1").unwrap();
        assert_eq!(
            config.get_json("transport/link/tcp/so_sndbuf").unwrap(),
            "8192"
        );
        assert_eq!(
            config.get_json("transport/link/tls/so_sndbuf").unwrap(),
            "8192"
        );
        let auto = MeshConfig {
            tcp_send_buffer_bytes: None,
            ..MeshConfig::default()
        };
        let config = auto.zenoh_config(MeshMode::Peer, "robot-1").unwrap();
        assert_eq!(
            config.get_json("transport/link/tcp/so_sndbuf").unwrap(),
            "null"
        );
        for bytes in [0, 100, 17 << 20] {
            let bad = MeshConfig {
                tcp_send_buffer_bytes: Some(bytes),
                ..MeshConfig::default()
            };
            let err = bad.validate("mesh").unwrap_err().to_string();
            assert!(err.contains("mesh.tcp_send_buffer_bytes"), "{err}");
        }
    }

    #[test]
    fn long_region_name_is_rejected() {
        let mesh = MeshConfig {
            region_name: Some("x".repeat(33)),
            ..MeshConfig::default()
        };
        let err = mesh.validate("mesh").unwrap_err().to_string();
        assert!(err.contains("mesh.region_name"), "{err}");
    }
}
