//! Secure mode: `[mesh.tls]` (this node's certificate, key and the mission CA) and
//! `[mesh.access]` (who the mission's nodes are, for the access-control rules).
//!
//! With `[mesh.tls]` set, every link is TLS 1.3 with mutual authentication (a neighbour
//! without a certificate from the mission CA is refused in the handshake), only `tls/`
//! endpoints are accepted (Zenoh is also told to refuse every other protocol), multicast
//! scouting must stay off, and the access-control rules of [`super::acl`] apply.

use std::path::{Path, PathBuf};

use meshslam_wire::{NodeId, RobotId};
use serde::{Deserialize, Serialize};
use x509_parser::extensions::ParsedExtension;

use crate::error::ConfigError;
use crate::mesh::DEFAULT_ROBOT_REGIONS;
use crate::pki;

/// `[mesh.tls]`: this node's identity on a secure mesh (files made by `meshslam-relay pki`).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The mission CA certificate (PEM), e.g. `ca.crt`: neighbours must present a
    /// certificate it signed.
    pub ca: PathBuf,
    /// This node's certificate (PEM), e.g. `robot-3.crt`; its common name is the node's
    /// identity for the access-control rules.
    pub cert: PathBuf,
    /// This node's private key (PEM, mode 0600), e.g. `robot-3.key`.
    pub key: PathBuf,
    /// Also check, when dialling, that the neighbour's certificate names the host or IP in
    /// the endpoint (issue certificates with `--san`). Off by default: mesh addresses
    /// change, and the neighbour's identity is checked by its common name either way.
    #[serde(default)]
    pub verify_name_on_connect: bool,
}

/// Most robots the access rules can name (`robot-1` ..= `robot-<robots>`).
pub const MAX_ACL_ROBOTS: u16 = 1_000;
/// Most relays the access rules can name.
pub const MAX_ACL_RELAYS: u16 = 256;

/// `[mesh.access]`: the mission's nodes, for the access-control rules of secure mode
/// (ignored without `[mesh.tls]`). Every node of a mission should have the same table.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AccessConfig {
    /// Robots `robot-1` ..= `robot-<robots>` may publish under their own keys.
    pub robots: u16,
    /// Relays `relay-1` ..= `relay-<relays>` may forward everything.
    pub relays: u16,
    /// Robots that carry a relay: they forward others' traffic, so they may send anything.
    pub router_robots: Vec<u16>,
    /// Console names (certificate `console-<name>`) that may command robots.
    pub consoles: Vec<String>,
    /// Revoked identities (certificate common names: `robot-3`, `relay-2`,
    /// `console-ops`): every node denies them everything, although their certificate
    /// still passes the TLS handshake (Zenoh's TLS takes no revocation list). For a lost
    /// or stolen robot or laptop; its number or name is retired with it.
    pub revoked: Vec<String>,
}

impl Default for AccessConfig {
    fn default() -> Self {
        Self {
            robots: DEFAULT_ROBOT_REGIONS,
            relays: 16,
            router_robots: Vec::new(),
            consoles: vec!["ops".to_owned()],
            revoked: Vec::new(),
        }
    }
}

impl AccessConfig {
    /// Checks every value; errors name the key (`<prefix>.<field>`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        if !(1..=MAX_ACL_ROBOTS).contains(&self.robots) {
            return Err(ConfigError::invalid(
                format!("{prefix}.robots"),
                format!("{} is outside 1 ..= {MAX_ACL_ROBOTS}", self.robots),
            ));
        }
        if self.relays > MAX_ACL_RELAYS {
            return Err(ConfigError::invalid(
                format!("{prefix}.relays"),
                format!("{} is above {MAX_ACL_RELAYS}", self.relays),
            ));
        }
        for (i, &r) in self.router_robots.iter().enumerate() {
            if r == 0 || r > self.robots {
                return Err(ConfigError::invalid(
                    format!("{prefix}.router_robots[{i}]"),
                    format!(
                        "robot {r} is not in 1 ..= {} ({prefix}.robots)",
                        self.robots
                    ),
                ));
            }
        }
        for (i, name) in self.consoles.iter().enumerate() {
            pki::check_console_name(name).map_err(|e| {
                ConfigError::invalid(format!("{prefix}.consoles[{i}]"), e.to_string())
            })?;
        }
        for (i, name) in self.revoked.iter().enumerate() {
            check_identity(name)
                .map_err(|reason| ConfigError::invalid(format!("{prefix}.revoked[{i}]"), reason))?;
        }
        if self.relays == 0 && self.router_robots.is_empty() {
            return Err(ConfigError::invalid(
                format!("{prefix}.relays"),
                "0 relays and no router_robots: nothing could forward traffic",
            ));
        }
        Ok(())
    }
}

/// Checks that `name` is a node identity a certificate can carry: `robot-<n>`,
/// `relay-<n>` or `console-<name>`.
fn check_identity(name: &str) -> Result<(), String> {
    if let Some(console) = name.strip_prefix("console-") {
        return pki::check_console_name(console).map_err(|e| e.to_string());
    }
    match name.parse::<NodeId>() {
        Ok(NodeId::Robot(RobotId(n)) | NodeId::Relay(n)) if n > 0 => Ok(()),
        _ => Err(format!(
            "{name:?} is not a node identity (robot-<n>, relay-<n> with n >= 1, or console-<name>)"
        )),
    }
}

impl TlsConfig {
    /// Checks that the files exist, hold what they should, and belong together; errors
    /// name the key (`<prefix>.ca`, ...) and the file.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let key_of = |field: &str| format!("{prefix}.{field}");
        for (field, path) in [("ca", &self.ca), ("cert", &self.cert), ("key", &self.key)] {
            if path.as_os_str().is_empty() {
                return Err(ConfigError::invalid(
                    key_of(field),
                    "is missing: secure mode needs ca, cert and key (see `meshslam-relay pki`)",
                ));
            }
        }
        let ca = read_cert(&self.ca).map_err(|e| ConfigError::invalid(key_of("ca"), e))?;
        let cert = read_cert(&self.cert).map_err(|e| ConfigError::invalid(key_of("cert"), e))?;
        check_key(&self.key).map_err(|e| ConfigError::invalid(key_of("key"), e))?;
        let (ca, cert) = (parse(&ca), parse(&cert));
        match (ca, cert) {
            (Ok(ca), Ok(cert)) => {
                if !ca.is_ca() {
                    return Err(ConfigError::invalid(
                        key_of("ca"),
                        format!("{} is not a CA certificate", self.ca.display()),
                    ));
                }
                // Same name and, when both carry them, the same key identifier (two CAs
                // made by `pki init` share the default name).
                let ski = ca
                    .extensions()
                    .iter()
                    .find_map(|e| match e.parsed_extension() {
                        ParsedExtension::SubjectKeyIdentifier(k) => Some(k.0.to_vec()),
                        _ => None,
                    });
                let aki = cert
                    .extensions()
                    .iter()
                    .find_map(|e| match e.parsed_extension() {
                        ParsedExtension::AuthorityKeyIdentifier(a) => {
                            a.key_identifier.as_ref().map(|k| k.0.to_vec())
                        }
                        _ => None,
                    });
                let keys_differ = matches!((&ski, &aki), (Some(s), Some(a)) if s != a);
                if cert.issuer().as_raw() != ca.subject().as_raw() || keys_differ {
                    return Err(ConfigError::invalid(
                        key_of("cert"),
                        format!(
                            "{} was not issued by the CA in {}",
                            self.cert.display(),
                            self.ca.display()
                        ),
                    ));
                }
                Ok(())
            }
            (Err(e), _) => Err(ConfigError::invalid(
                key_of("ca"),
                format!("{}: {e}", self.ca.display()),
            )),
            (_, Err(e)) => Err(ConfigError::invalid(
                key_of("cert"),
                format!("{}: {e}", self.cert.display()),
            )),
        }
    }

    /// The `transport/link/tls` object for Zenoh.
    pub fn zenoh_tls(&self) -> serde_json::Value {
        let path = |p: &Path| p.to_string_lossy().into_owned();
        serde_json::json!({
            "root_ca_certificate": path(&self.ca),
            "listen_certificate": path(&self.cert),
            "listen_private_key": path(&self.key),
            "connect_certificate": path(&self.cert),
            "connect_private_key": path(&self.key),
            "enable_mtls": true,
            "verify_name_on_connect": self.verify_name_on_connect,
        })
    }
}

fn read_cert(path: &Path) -> Result<Vec<u8>, String> {
    let pem = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    pki::parse_cert_pem(path, &pem).map_err(|e| e.to_string())
}

fn parse(der: &[u8]) -> Result<x509_parser::certificate::X509Certificate<'_>, String> {
    x509_parser::parse_x509_certificate(der)
        .map(|(_, c)| c)
        .map_err(|e| format!("not an X.509 certificate: {e}"))
}

fn check_key(path: &Path) -> Result<(), String> {
    let pem = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    match x509_parser::pem::parse_x509_pem(&pem) {
        Ok((_, block)) if block.label.ends_with("PRIVATE KEY") => {}
        Ok((_, block)) => {
            return Err(format!(
                "{} holds a {:?} block, not a private key",
                path.display(),
                block.label
            ));
        }
        Err(e) => return Err(format!("{}: not a PEM private key: {e}", path.display())),
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        let mode = std::fs::metadata(path)
            .map_err(|e| format!("{}: {e}", path.display()))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(format!(
                "{} is readable by others (mode {:o}); run `chmod 600` on it",
                path.display(),
                mode & 0o777
            ));
        }
    }
    Ok(())
}
