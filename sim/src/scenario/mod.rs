//! Scenario scripts: timed events (cut a link, partition a set of nodes, heal, kill or
//! restart a node, move a node, change loss) applied on top of the radio model, in time
//! order, deterministically. File format: docs/radio.md; example: sim/scenarios/.

mod parse;
mod player;

pub use parse::{Action, Event, Scenario};
pub use player::{ScenarioPlayer, ScenarioState};

/// Errors loading a scenario; each names the file position or key.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: line {line}: event {index}: {message}")]
    Event {
        file: String,
        line: usize,
        index: usize,
        message: String,
    },
}

#[cfg(test)]
mod tests;
