//! `meshslam-relay pki ...`: the command-line face of [`super`].

use std::path::PathBuf;
use std::time::SystemTime;

use super::{CaOptions, Identity, IssueOptions, PkiError, Written, init_ca, issue};

/// `meshslam-relay pki <command>`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum PkiCommand {
    /// Create the mission CA: DIR/ca.crt and DIR/ca.key (mode 0600). Keep ca.key off the
    /// robots: it is needed only to issue certificates.
    Init(InitArgs),
    /// Issue a node certificate signed by the mission CA: DIR/<name>.crt and
    /// DIR/<name>.key (mode 0600), where <name> is robot-N, relay-N or console-NAME.
    Issue(IssueArgs),
}

#[derive(Debug, Clone, clap::Args)]
pub struct InitArgs {
    /// Directory to write ca.crt and ca.key into (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The CA's common name.
    #[arg(long, value_name = "NAME", default_value = super::DEFAULT_CA_NAME)]
    pub name: String,
    /// Validity in days.
    #[arg(long, value_name = "DAYS", default_value_t = super::DEFAULT_CA_DAYS)]
    pub days: u32,
    /// Replace existing files.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Clone, clap::Args)]
#[command(group(clap::ArgGroup::new("who").required(true).args(["robot", "relay", "console"])))]
pub struct IssueArgs {
    /// A robot's certificate (common name robot-N).
    #[arg(long, value_name = "N")]
    pub robot: Option<u16>,
    /// A relay's certificate (common name relay-N).
    #[arg(long, value_name = "N")]
    pub relay: Option<u16>,
    /// An operator console's certificate (common name console-NAME).
    #[arg(long, value_name = "NAME")]
    pub console: Option<String>,
    /// The CA directory made by `pki init` (ca.crt, ca.key).
    #[arg(long, value_name = "DIR")]
    pub ca: PathBuf,
    /// Directory to write the certificate and key into (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Extra subject alternative name (IP address or DNS name) for
    /// mesh.tls.verify_name_on_connect; repeat for several. The common name is always one.
    #[arg(long = "san", value_name = "NAME")]
    pub sans: Vec<String>,
    /// Validity in days (capped at the CA's own expiry).
    #[arg(long, value_name = "DAYS", default_value_t = super::DEFAULT_NODE_DAYS)]
    pub days: u32,
    /// Replace existing files.
    #[arg(long)]
    pub force: bool,
}

impl IssueArgs {
    fn identity(&self) -> Result<Identity, PkiError> {
        match (&self.robot, &self.relay, &self.console) {
            (Some(n), None, None) => Ok(Identity::Robot(*n)),
            (None, Some(n), None) => Ok(Identity::Relay(*n)),
            (None, None, Some(name)) => Ok(Identity::Console(name.clone())),
            _ => Err(PkiError::Invalid {
                what: "identity",
                reason: "give exactly one of --robot, --relay, --console".to_owned(),
            }),
        }
    }
}

/// Runs a PKI command at time `now`; returns what was written.
pub fn run(command: &PkiCommand, now: SystemTime) -> Result<Written, PkiError> {
    match command {
        PkiCommand::Init(a) => init_ca(
            &a.out,
            &CaOptions {
                name: a.name.clone(),
                days: a.days,
                force: a.force,
            },
            now,
        ),
        PkiCommand::Issue(a) => issue(
            &a.ca,
            &a.out,
            &a.identity()?,
            &IssueOptions {
                sans: a.sans.clone(),
                days: a.days,
                force: a.force,
            },
            now,
        ),
    }
}

/// The process exit code for a PKI error: 2 when the operator's input is wrong (bad
/// arguments, existing files, a bad CA), 1 for I/O and generation failures.
pub fn exit_code(err: &PkiError) -> u8 {
    match err {
        PkiError::Exists { .. } | PkiError::BadFile { .. } | PkiError::Invalid { .. } => 2,
        PkiError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => 2,
        PkiError::Io { .. } | PkiError::Generate(_) => 1,
    }
}
