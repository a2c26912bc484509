//! The relay's configuration: `[mesh]` settings plus identity and telemetry period.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::layers;
use crate::mesh::{MeshConfig, TlsConfig};
use crate::pki::cli::PkiCommand;

/// Effective relay configuration (defaults < file < flags).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RelayConfig {
    /// This relay's number; its liveliness token is `alive/relay/<id>`.
    pub relay_id: u16,
    /// Mission name: the key-expression namespace shared by every node of one mission.
    pub mission: String,
    /// Link telemetry is published this often.
    pub telemetry_period_ms: u64,
    pub mesh: MeshConfig,
}

impl Default for RelayConfig {
    fn default() -> Self {
        Self {
            relay_id: 1,
            mission: "sar".to_owned(),
            telemetry_period_ms: 1_000,
            mesh: MeshConfig {
                listen: vec!["tcp/0.0.0.0:7447".to_owned()],
                // A relay is infrastructure: it starts even when the relays it dials are
                // not up yet and keeps retrying them (like zenohd).
                connect_timeout_ms: 0,
                ..MeshConfig::default()
            },
        }
    }
}

impl RelayConfig {
    /// The default region name of this relay.
    pub fn region_name(&self) -> String {
        self.mesh
            .region_name
            .clone()
            .unwrap_or_else(|| format!("relay-{}", self.relay_id))
    }

    /// Checks every value; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_mission(&self.mission)?;
        if !(100..=60_000).contains(&self.telemetry_period_ms) {
            return Err(ConfigError::invalid(
                "telemetry_period_ms",
                format!("{} is outside 100 ..= 60000", self.telemetry_period_ms),
            ));
        }
        self.mesh.validate("mesh")
    }
}

/// Command-line flags of `meshslam-relay`. Every flag overrides the file.
#[derive(Debug, Clone, Default, clap::Parser)]
#[command(
    name = "meshslam-relay",
    version,
    about = "meshslam relay: a Zenoh router for relay nodes, with link telemetry"
)]
pub struct RelayArgs {
    /// TOML config file (keys as printed by --print-config).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Relay number (relay_id).
    #[arg(long = "id", value_name = "N")]
    pub relay_id: Option<u16>,
    /// Mission name (mission).
    #[arg(long)]
    pub mission: Option<String>,
    /// telemetry_period_ms.
    #[arg(long, value_name = "MS")]
    pub telemetry_period_ms: Option<u64>,
    #[command(flatten)]
    pub mesh: MeshArgs,
    #[command(subcommand)]
    pub command: Option<RelayCommand>,
}

/// Subcommands of `meshslam-relay` (without one, it runs the relay).
#[derive(Debug, Clone, clap::Subcommand)]
pub enum RelayCommand {
    /// The mission PKI for secure mode: `pki init` (the CA), `pki issue` (a node's
    /// certificate). See docs/security.md.
    #[command(subcommand)]
    Pki(PkiCommand),
}

impl RelayArgs {
    /// Builds and validates the effective configuration.
    pub fn load(&self) -> Result<RelayConfig, ConfigError> {
        let mut config: RelayConfig = layers::load_file(self.config.as_deref())?;
        if let Some(v) = self.relay_id {
            config.relay_id = v;
        }
        if let Some(v) = &self.mission {
            config.mission = v.clone();
        }
        if let Some(v) = self.telemetry_period_ms {
            config.telemetry_period_ms = v;
        }
        self.mesh.apply(&mut config.mesh);
        config.validate()?;
        Ok(config)
    }
}

/// The `[mesh]` flags every meshslam binary takes (flattened into its own flags).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct MeshArgs {
    /// Listen endpoint (mesh.listen); repeat for several, replaces the file's list.
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint to dial (mesh.connect); repeat for several, replaces the file's list.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Dial nothing (mesh.connect = []).
    #[arg(long, conflicts_with = "connect")]
    pub no_connect: bool,
    /// mesh.connect_timeout_ms (0: start at once, keep dialling in the background).
    #[arg(long, value_name = "MS")]
    pub connect_timeout_ms: Option<u64>,
    /// mesh.lease_ms.
    #[arg(long, value_name = "MS")]
    pub lease_ms: Option<u64>,
    /// mesh.multicast_scouting.
    #[arg(long, value_name = "BOOL")]
    pub multicast_scouting: Option<bool>,
    /// mesh.gossip_scouting.
    #[arg(long, value_name = "BOOL")]
    pub gossip_scouting: Option<bool>,
    /// mesh.region_name.
    #[arg(long, value_name = "NAME")]
    pub region_name: Option<String>,
    /// Peer region to relay between when running as a router (mesh.south_regions);
    /// repeat, replaces the list.
    #[arg(long = "south-region", value_name = "NAME")]
    pub south_regions: Vec<String>,
    /// Secure mode: the mission CA certificate (mesh.tls.ca).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// Secure mode: this node's certificate (mesh.tls.cert).
    #[arg(long, value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// Secure mode: this node's private key (mesh.tls.key).
    #[arg(long, value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
    /// mesh.tls.verify_name_on_connect.
    #[arg(long, value_name = "BOOL")]
    pub tls_verify_name_on_connect: Option<bool>,
}

impl MeshArgs {
    /// Applies the flags that were given on top of `mesh`.
    pub fn apply(&self, mesh: &mut MeshConfig) {
        if !self.listen.is_empty() {
            mesh.listen.clone_from(&self.listen);
        }
        if self.no_connect {
            mesh.connect.clear();
        }
        if !self.connect.is_empty() {
            mesh.connect.clone_from(&self.connect);
        }
        if let Some(v) = self.connect_timeout_ms {
            mesh.connect_timeout_ms = v;
        }
        if let Some(v) = self.lease_ms {
            mesh.lease_ms = v;
        }
        if let Some(v) = self.multicast_scouting {
            mesh.multicast_scouting = v;
        }
        if let Some(v) = self.gossip_scouting {
            mesh.gossip_scouting = v;
        }
        if let Some(v) = &self.region_name {
            mesh.region_name = Some(v.clone());
        }
        if !self.south_regions.is_empty() {
            mesh.south_regions.clone_from(&self.south_regions);
        }
        let any_tls = self.tls_ca.is_some()
            || self.tls_cert.is_some()
            || self.tls_key.is_some()
            || self.tls_verify_name_on_connect.is_some();
        if any_tls {
            // A flag without the others (and no [mesh.tls] in the file) leaves the rest
            // empty, which validation names.
            let tls = mesh.tls.get_or_insert_with(TlsConfig::default);
            if let Some(v) = &self.tls_ca {
                tls.ca.clone_from(v);
            }
            if let Some(v) = &self.tls_cert {
                tls.cert.clone_from(v);
            }
            if let Some(v) = &self.tls_key {
                tls.key.clone_from(v);
            }
            if let Some(v) = self.tls_verify_name_on_connect {
                tls.verify_name_on_connect = v;
            }
        }
    }
}

/// Checks a mission name (the `mission` key of every binary's config).
pub fn check_mission(mission: &str) -> Result<meshslam_wire::MissionId, ConfigError> {
    meshslam_wire::MissionId::new(mission)
        .map_err(|err| ConfigError::invalid("mission", format!("{mission:?}: {err}")))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_toml() {
        let config = RelayConfig::default();
        config.validate().unwrap();
        let text = layers::to_toml(&config).unwrap();
        let back: RelayConfig = layers::parse_str(&text, Path::new("printed.toml")).unwrap();
        assert_eq!(back, config);
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let err = layers::parse_str::<RelayConfig>(
            "relay_id = 3\n[mesh]\nlisten = []\nlistne = []\n",
            Path::new("relay.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("relay.toml"), "{err}");
        assert!(err.contains("listne"), "{err}");
        assert!(err.contains("line 4"), "{err}");
    }

    #[test]
    fn flags_override_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("relay.toml");
        std::fs::write(&path, "relay_id = 3\nmission = \"m1\"\n").unwrap();
        let args = RelayArgs {
            config: Some(path),
            relay_id: Some(4),
            mesh: MeshArgs {
                listen: vec!["tcp/127.0.0.1:7000".into()],
                ..MeshArgs::default()
            },
            ..RelayArgs::default()
        };
        let config = args.load().unwrap();
        assert_eq!(config.relay_id, 4);
        assert_eq!(config.mission, "m1");
        assert_eq!(config.mesh.listen, vec!["tcp/127.0.0.1:7000".to_owned()]);
    }

    #[test]
    fn tls_flags_turn_on_secure_mode_and_a_partial_set_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let args = RelayArgs {
            mesh: MeshArgs {
                listen: vec!["tls/127.0.0.1:7000".into()],
                tls_ca: Some(dir.path().join("ca.crt")),
                ..MeshArgs::default()
            },
            ..RelayArgs::default()
        };
        let err = args.load().unwrap_err().to_string();
        assert!(
            err.contains("mesh.tls.cert") && err.contains("missing"),
            "{err}"
        );
        let mut mesh = MeshConfig::default();
        MeshArgs {
            tls_ca: Some("a".into()),
            tls_cert: Some("b".into()),
            tls_key: Some("c".into()),
            tls_verify_name_on_connect: Some(true),
            ..MeshArgs::default()
        }
        .apply(&mut mesh);
        assert_eq!(
            mesh.tls,
            Some(TlsConfig {
                ca: "a".into(),
                cert: "b".into(),
                key: "c".into(),
                verify_name_on_connect: true,
            })
        );
    }

    #[test]
    fn out_of_range_period_names_the_key() {
        let args = RelayArgs {
            telemetry_period_ms: Some(5),
            ..RelayArgs::default()
        };
        let err = args.load().unwrap_err().to_string();
        assert!(err.contains("telemetry_period_ms"), "{err}");
    }

    #[test]
    fn secure_example_configs_in_deploy_parse_and_name_their_files() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/examples");
        let c: RelayConfig = layers::load_file(Some(&root.join("relay-secure.toml"))).unwrap();
        let tls = c.mesh.tls.clone().unwrap();
        assert!(tls.key.ends_with("relay-1.key"));
        assert_eq!(c.mesh.access.robots, 4);
        // The example's files do not exist here: validation names the first one.
        let err = c.validate().unwrap_err().to_string();
        assert!(
            err.contains("mesh.tls.ca") && err.contains("ca.crt"),
            "{err}"
        );
    }

    #[test]
    fn example_config_in_deploy_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/examples/relay.toml");
        let c: RelayConfig = layers::load_file(Some(&path)).unwrap();
        c.validate().unwrap();
        assert_eq!(c.mesh.south_regions.len(), 4);
    }
}
