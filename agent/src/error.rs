//! Errors of the agent library.

use meshslam_relay::error::{ConfigError, RunError};

use crate::drive::DriveError;

/// Why the agent could not run.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The sensor driver could not start (missing or malformed replay file).
    #[error("drive: {0}")]
    Drive(#[from] DriveError),
    #[error(transparent)]
    Mesh(#[from] RunError),
}

impl AgentError {
    /// Process exit code: 2 for what the operator must fix (config, drive file,
    /// unreachable endpoint), 1 for failures at run time.
    pub fn exit_code(&self) -> u8 {
        match self {
            AgentError::Config(_) | AgentError::Drive(_) => 2,
            AgentError::Mesh(err) => err.exit_code(),
        }
    }
}

impl meshslam_relay::app::ExitCodeError for AgentError {
    fn exit_code(&self) -> u8 {
        AgentError::exit_code(self)
    }
}
