//! A network namespace that is deleted when dropped (probing and tests).

use super::command::{CommandError, run_in};

/// `ip netns add <name>`; `ip netns del <name>` on drop.
#[derive(Debug)]
pub struct Netns {
    name: String,
}

impl Netns {
    pub fn create(name: impl Into<String>) -> Result<Self, CommandError> {
        let name = name.into();
        // A leftover from a killed run would make `add` fail.
        let _ = run_in(None, "ip", &["netns", "del", &name], None);
        run_in(None, "ip", &["netns", "add", &name], None)?;
        let ns = Self { name };
        ns.run("ip", &["link", "set", "lo", "up"])?;
        Ok(ns)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Runs a command inside the namespace.
    pub fn run(&self, program: &str, args: &[&str]) -> Result<String, CommandError> {
        run_in(Some(&self.name), program, args, None)
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        if let Err(e) = run_in(None, "ip", &["netns", "del", &self.name], None) {
            tracing::warn!("could not delete network namespace {}: {e}", self.name);
        }
    }
}
