//! The mission PKI: one certificate authority per mission and one certificate per node.
//!
//! `meshslam-relay pki init --out DIR` makes the mission CA (`DIR/ca.crt`, `DIR/ca.key`);
//! `meshslam-relay pki issue --robot 3 --ca DIR --out DIR` makes `DIR/robot-3.crt` and
//! `DIR/robot-3.key`, signed by it. A node's identity is its certificate's common name
//! (`robot-3`, `relay-1`, `console-ops`): Zenoh's access control matches it
//! (`cert_common_names`, see [`crate::mesh::acl`]), so whoever holds `robot-3.key` may
//! publish as robot 3 and nothing else.
//!
//! Keys are ECDSA P-256 (rcgen on ring), written with mode 0600; every file is written to a
//! temp file in the same directory, fsynced and renamed (a crash leaves the old file or the
//! new one, never half of one). Existing files are never overwritten unless asked to.
//! Node certificates carry both TLS usages (a node listens and dials) and a DNS name equal
//! to the common name plus any `--san` (IP addresses or host names) for
//! `mesh.tls.verify_name_on_connect`. See docs/security.md.

pub mod cli;

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use meshslam_wire::{NodeId, RobotId};
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose, PublicKeyData as _,
};

/// File name of the CA certificate in a CA directory.
pub const CA_CERT_FILE: &str = "ca.crt";
/// File name of the CA private key in a CA directory.
pub const CA_KEY_FILE: &str = "ca.key";
/// Organisation name written into every certificate's subject.
pub const ORGANIZATION: &str = "meshslam";
/// Default CA common name.
pub const DEFAULT_CA_NAME: &str = "meshslam mission CA";
/// Default validity of a CA (10 years: a CA outliving its mission is harmless, a CA
/// expiring mid-mission takes every link down).
pub const DEFAULT_CA_DAYS: u32 = 3_650;
/// Default validity of a node certificate.
pub const DEFAULT_NODE_DAYS: u32 = 1_095;
/// Certificates start to be valid this long before "now": robots without GPS or NTP may
/// have clocks that lag.
pub const BACKDATE: Duration = Duration::from_secs(24 * 3_600);
/// Longest console name (the common name is `console-<name>`).
pub const MAX_CONSOLE_NAME_BYTES: usize = 32;

/// Why a PKI command failed.
#[derive(Debug, thiserror::Error)]
pub enum PkiError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} already exists (pass --force to replace it)")]
    Exists { path: PathBuf },
    #[error("{path}: {reason}")]
    BadFile { path: PathBuf, reason: String },
    #[error("invalid {what}: {reason}")]
    Invalid { what: &'static str, reason: String },
    #[error("certificate generation failed: {0}")]
    Generate(#[from] rcgen::Error),
}

fn io_at(path: &Path) -> impl FnOnce(std::io::Error) -> PkiError + '_ {
    move |source| PkiError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Who a node certificate is for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Identity {
    Robot(u16),
    Relay(u16),
    /// An operator console, by name (`[A-Za-z0-9_-]`, at most 32 bytes).
    Console(String),
}

impl Identity {
    /// Checks the identity (robot and relay numbers start at 1; console names are plain).
    pub fn validate(&self) -> Result<(), PkiError> {
        match self {
            Identity::Robot(0) | Identity::Relay(0) => Err(PkiError::Invalid {
                what: "node number",
                reason: "robot and relay numbers start at 1".to_owned(),
            }),
            Identity::Robot(_) | Identity::Relay(_) => Ok(()),
            Identity::Console(name) => check_console_name(name),
        }
    }

    /// The certificate's common name: `robot-3`, `relay-1` (the node's wire name) or
    /// `console-<name>`.
    pub fn common_name(&self) -> String {
        match self {
            Identity::Robot(n) => NodeId::Robot(RobotId(*n)).to_string(),
            Identity::Relay(n) => NodeId::Relay(*n).to_string(),
            Identity::Console(name) => console_common_name(name),
        }
    }
}

/// The common name of console `name`.
pub fn console_common_name(name: &str) -> String {
    format!("console-{name}")
}

/// Checks a console name (`[A-Za-z0-9_-]{1,32}`).
pub fn check_console_name(name: &str) -> Result<(), PkiError> {
    let bad = |reason: String| PkiError::Invalid {
        what: "console name",
        reason,
    };
    if name.is_empty() {
        return Err(bad("is empty".to_owned()));
    }
    if name.len() > MAX_CONSOLE_NAME_BYTES {
        return Err(bad(format!(
            "{name:?} is longer than {MAX_CONSOLE_NAME_BYTES} bytes"
        )));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        return Err(bad(format!("{name:?} may only hold A-Z a-z 0-9 - _")));
    }
    Ok(())
}

/// Options of `pki init`.
#[derive(Debug, Clone)]
pub struct CaOptions {
    /// The CA's common name.
    pub name: String,
    pub days: u32,
    /// Replace existing files.
    pub force: bool,
}

impl Default for CaOptions {
    fn default() -> Self {
        Self {
            name: DEFAULT_CA_NAME.to_owned(),
            days: DEFAULT_CA_DAYS,
            force: false,
        }
    }
}

/// Options of `pki issue`.
#[derive(Debug, Clone)]
pub struct IssueOptions {
    /// Extra subject alternative names: IP addresses or DNS names.
    pub sans: Vec<String>,
    pub days: u32,
    /// Replace existing files.
    pub force: bool,
}

impl Default for IssueOptions {
    fn default() -> Self {
        Self {
            sans: Vec::new(),
            days: DEFAULT_NODE_DAYS,
            force: false,
        }
    }
}

/// A certificate and its key, as written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Written {
    pub cert: PathBuf,
    pub key: PathBuf,
    pub common_name: String,
    pub not_after: SystemTime,
}

fn check_days(days: u32) -> Result<(), PkiError> {
    if (1..=36_500).contains(&days) {
        Ok(())
    } else {
        Err(PkiError::Invalid {
            what: "validity",
            reason: format!("{days} days is outside 1 ..= 36500"),
        })
    }
}

fn validity(
    params: &mut CertificateParams,
    now: SystemTime,
    days: u32,
) -> Result<SystemTime, PkiError> {
    check_days(days)?;
    let not_before = now.checked_sub(BACKDATE).unwrap_or(SystemTime::UNIX_EPOCH);
    let not_after = now + Duration::from_secs(u64::from(days) * 86_400);
    params.not_before = time::OffsetDateTime::from(not_before);
    params.not_after = time::OffsetDateTime::from(not_after);
    Ok(not_after)
}

fn subject(common_name: &str) -> DistinguishedName {
    let mut dn = DistinguishedName::new();
    dn.push(DnType::OrganizationName, ORGANIZATION);
    dn.push(DnType::CommonName, common_name);
    dn
}

fn ca_params(name: &str) -> CertificateParams {
    let mut params = CertificateParams::default();
    params.distinguished_name = subject(name);
    // Path length 0: the CA signs node certificates only, never another CA.
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    params
}

/// Creates the mission CA in `out` (created if missing): `ca.crt` and `ca.key` (0600).
pub fn init_ca(out: &Path, options: &CaOptions, now: SystemTime) -> Result<Written, PkiError> {
    if options.name.trim().is_empty() || options.name.len() > 64 {
        return Err(PkiError::Invalid {
            what: "CA name",
            reason: format!("{:?} must be 1 to 64 bytes", options.name),
        });
    }
    let cert_path = out.join(CA_CERT_FILE);
    let key_path = out.join(CA_KEY_FILE);
    refuse_existing(&[&cert_path, &key_path], options.force)?;
    let mut params = ca_params(&options.name);
    let not_after = validity(&mut params, now, options.days)?;
    let key = KeyPair::generate()?;
    let cert = params.self_signed(&key)?;
    fs::create_dir_all(out).map_err(io_at(out))?;
    // Key first: a certificate without its key is useless, a key without a certificate is
    // harmless.
    write_atomic(&key_path, key.serialize_pem().as_bytes(), 0o600)?;
    write_atomic(&cert_path, cert.pem().as_bytes(), 0o644)?;
    Ok(Written {
        cert: cert_path,
        key: key_path,
        common_name: options.name.clone(),
        not_after,
    })
}

/// The CA of a CA directory, loaded and checked.
struct LoadedCa {
    issuer: Issuer<'static, KeyPair>,
    subject_raw: Vec<u8>,
    not_after_unix: i64,
}

fn read_text(path: &Path) -> Result<String, PkiError> {
    fs::read_to_string(path).map_err(io_at(path))
}

fn load_ca(ca_dir: &Path) -> Result<LoadedCa, PkiError> {
    let cert_path = ca_dir.join(CA_CERT_FILE);
    let key_path = ca_dir.join(CA_KEY_FILE);
    let cert_pem = read_text(&cert_path)?;
    let key_pem = read_text(&key_path)?;
    let bad = |path: &Path, reason: String| PkiError::BadFile {
        path: path.to_owned(),
        reason,
    };
    let der = parse_cert_pem(&cert_path, cert_pem.as_bytes())?;
    let (_, cert) = x509_parser::parse_x509_certificate(&der)
        .map_err(|e| bad(&cert_path, format!("not an X.509 certificate: {e}")))?;
    if !cert.is_ca() {
        return Err(bad(&cert_path, "is not a CA certificate".to_owned()));
    }
    let name = cert
        .subject()
        .iter_common_name()
        .next()
        .and_then(|cn| cn.as_str().ok())
        .ok_or_else(|| bad(&cert_path, "has no common name".to_owned()))?
        .to_owned();
    let key = KeyPair::from_pem(&key_pem)
        .map_err(|e| bad(&key_path, format!("not a private key in PEM: {e}")))?;
    if key.subject_public_key_info() != cert.public_key().raw {
        return Err(bad(
            &key_path,
            format!("does not belong to {}", cert_path.display()),
        ));
    }
    let subject_raw = cert.subject().as_raw().to_vec();
    let not_after_unix = cert.validity().not_after.timestamp();
    Ok(LoadedCa {
        issuer: Issuer::new(ca_params(&name), key),
        subject_raw,
        not_after_unix,
    })
}

/// Decodes the first `CERTIFICATE` block of a PEM file.
pub fn parse_cert_pem(path: &Path, pem: &[u8]) -> Result<Vec<u8>, PkiError> {
    let (_, block) = x509_parser::pem::parse_x509_pem(pem).map_err(|e| PkiError::BadFile {
        path: path.to_owned(),
        reason: format!("not a PEM certificate: {e}"),
    })?;
    if block.label != "CERTIFICATE" {
        return Err(PkiError::BadFile {
            path: path.to_owned(),
            reason: format!("holds a {:?} block, not a CERTIFICATE", block.label),
        });
    }
    Ok(block.contents)
}

/// The common name of the certificate in PEM file `path`.
pub fn cert_common_name(path: &Path) -> Result<String, PkiError> {
    let pem = fs::read(path).map_err(io_at(path))?;
    let der = parse_cert_pem(path, &pem)?;
    let (_, cert) = x509_parser::parse_x509_certificate(&der).map_err(|e| PkiError::BadFile {
        path: path.to_owned(),
        reason: format!("not an X.509 certificate: {e}"),
    })?;
    cert.subject()
        .iter_common_name()
        .next()
        .and_then(|cn| cn.as_str().ok())
        .map(str::to_owned)
        .ok_or_else(|| PkiError::BadFile {
            path: path.to_owned(),
            reason: "has no common name".to_owned(),
        })
}

/// Issues a certificate for `identity`, signed by the CA in `ca_dir`, into `out`
/// (`<common name>.crt` and `<common name>.key`, 0600).
pub fn issue(
    ca_dir: &Path,
    out: &Path,
    identity: &Identity,
    options: &IssueOptions,
    now: SystemTime,
) -> Result<Written, PkiError> {
    identity.validate()?;
    let cn = identity.common_name();
    let cert_path = out.join(format!("{cn}.crt"));
    let key_path = out.join(format!("{cn}.key"));
    refuse_existing(&[&cert_path, &key_path], options.force)?;
    let ca = load_ca(ca_dir)?;

    let mut sans = vec![cn.clone()];
    for san in &options.sans {
        if !sans.contains(san) {
            sans.push(san.clone());
        }
    }
    let mut params = CertificateParams::new(sans).map_err(|e| PkiError::Invalid {
        what: "subject alternative name",
        reason: e.to_string(),
    })?;
    params.distinguished_name = subject(&cn);
    params.is_ca = IsCa::ExplicitNoCa;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    // Every node both listens (server) and dials (client) on the mesh.
    params.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    params.use_authority_key_identifier_extension = true;
    let mut not_after = validity(&mut params, now, options.days)?;
    // Never outlive the CA: the link would fail at the CA's expiry anyway.
    let ca_end =
        SystemTime::UNIX_EPOCH + Duration::from_secs(u64::try_from(ca.not_after_unix).unwrap_or(0));
    if not_after > ca_end {
        params.not_after = time::OffsetDateTime::from(ca_end);
        not_after = ca_end;
    }
    let key = KeyPair::generate()?;
    let cert = params.signed_by(&key, &ca.issuer)?;

    // The issued certificate must name the CA exactly as the CA names itself, or no
    // verifier will chain it (a CA made elsewhere with other string types would not).
    let (_, parsed) =
        x509_parser::parse_x509_certificate(cert.der()).map_err(|e| PkiError::Invalid {
            what: "issued certificate",
            reason: e.to_string(),
        })?;
    if parsed.issuer().as_raw() != ca.subject_raw.as_slice() {
        return Err(PkiError::BadFile {
            path: ca_dir.join(CA_CERT_FILE),
            reason: "its subject cannot be reproduced; use a CA made by `meshslam-relay pki init`"
                .to_owned(),
        });
    }
    fs::create_dir_all(out).map_err(io_at(out))?;
    write_atomic(&key_path, key.serialize_pem().as_bytes(), 0o600)?;
    write_atomic(&cert_path, cert.pem().as_bytes(), 0o644)?;
    Ok(Written {
        cert: cert_path,
        key: key_path,
        common_name: cn,
        not_after,
    })
}

fn refuse_existing(paths: &[&Path], force: bool) -> Result<(), PkiError> {
    if force {
        return Ok(());
    }
    for path in paths {
        if path.exists() {
            return Err(PkiError::Exists {
                path: (*path).to_owned(),
            });
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically with permission `mode`: a fresh temp file in the
/// same directory (created with `mode`, so a key is never readable by others, not even
/// briefly), fsync, rename over `path`, fsync of the directory.
pub fn write_atomic(path: &Path, bytes: &[u8], mode: u32) -> Result<(), PkiError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| -> Result<(), PkiError> {
        let mut options = fs::OpenOptions::new();
        options.write(true).create_new(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt as _;
            options.mode(mode);
        }
        #[cfg(not(unix))]
        let _ = mode;
        let mut file = options.open(&tmp).map_err(io_at(&tmp))?;
        file.write_all(bytes).map_err(io_at(&tmp))?;
        file.sync_all().map_err(io_at(&tmp))?;
        drop(file);
        fs::rename(&tmp, path).map_err(io_at(path))?;
        if let Ok(d) = fs::File::open(dir) {
            d.sync_all().map_err(io_at(dir))?;
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests;
