//! The console's error type: the shared node errors (config, mesh) plus what only the
//! console does (its HTTP server, MCAP recording and replay, the Foxglove bridge).

use std::path::PathBuf;

use meshslam_relay::app::ExitCodeError;
use meshslam_relay::error::{ConfigError, RunError};

#[derive(Debug, thiserror::Error)]
pub enum ConsoleError {
    /// Configuration and mesh errors, as for every node.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The web UI's HTTP server failed while serving.
    #[error("http server on {addr}: {reason}")]
    Http { addr: String, reason: String },
    /// `--record`: the MCAP file could not be created or written.
    #[error("recording {path}: {reason}")]
    Record { path: PathBuf, reason: String },
    /// `replay`: the MCAP file could not be read, or is not an MCAP the console wrote.
    #[error("replaying {path}: {reason}")]
    Replay { path: PathBuf, reason: String },
    /// The Foxglove WebSocket server could not start.
    #[error("foxglove server on {addr}: {reason}")]
    Foxglove { addr: String, reason: String },
    /// A background task of the console died.
    #[error("console task {what}: {reason}")]
    Task { what: &'static str, reason: String },
}

impl From<ConfigError> for ConsoleError {
    fn from(err: ConfigError) -> Self {
        ConsoleError::Run(RunError::Config(err))
    }
}

impl ConsoleError {
    /// 2 for what the operator must fix before starting (config, endpoints, files), 1
    /// otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            ConsoleError::Run(err) => err.exit_code(),
            ConsoleError::Replay { .. }
            | ConsoleError::Foxglove { .. }
            | ConsoleError::Record { .. } => 2,
            ConsoleError::Http { .. } | ConsoleError::Task { .. } => 1,
        }
    }
}

impl ExitCodeError for ConsoleError {
    fn exit_code(&self) -> u8 {
        ConsoleError::exit_code(self)
    }
}
