//! Errors of the relay library, also used by the agent for its mesh settings.

use std::path::PathBuf;

/// A configuration that cannot be used. Binaries exit with code 2 on it.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file could not be read.
    #[error("{path}: cannot read config file: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The config file is not valid TOML or has an unknown key or a wrongly typed value
    /// (the message carries line, column and key).
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// A value is out of range or malformed.
    #[error("invalid value for `{key}`: {reason}")]
    Invalid { key: String, reason: String },
}

impl ConfigError {
    pub fn invalid(key: impl Into<String>, reason: impl Into<String>) -> Self {
        ConfigError::Invalid {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// Why a node could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad configuration (exit code 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The session could not be opened: an endpoint could not be listened on or reached
    /// within `mesh.connect_timeout_ms` (exit code 2).
    #[error("cannot join the mesh (listen {listen:?}, connect {connect:?}): {reason}")]
    Open {
        listen: Vec<String>,
        connect: Vec<String>,
        reason: String,
    },
    /// A Zenoh operation failed after start-up.
    #[error("zenoh: {context}: {reason}")]
    Zenoh {
        context: &'static str,
        reason: String,
    },
}

impl RunError {
    /// The process exit code for this error: 2 for configuration and start-up errors the
    /// operator must fix, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            RunError::Config(_) | RunError::Open { .. } => 2,
            RunError::Zenoh { .. } => 1,
        }
    }

    pub fn zenoh(context: &'static str, err: impl std::fmt::Display) -> Self {
        RunError::Zenoh {
            context,
            reason: err.to_string(),
        }
    }
}
