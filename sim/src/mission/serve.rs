//! The main job's console: a real `meshslam-console` serving the operator's web UI at a
//! local address while the lockstep mission runs. The mission is simulated (no Zenoh), so
//! the console is fed ([`meshslam_console::start_fed`]) every message that reaches the
//! simulated console node over the radio-modelled mesh: what the operator at home would
//! see, with the same delays and cuts. It is a view only (commands are refused: a lockstep
//! mission runs faster than real time and its robots follow their own autonomy), and
//! nothing flows back into the simulation, so the report stays a function of the seed.

use anyhow::Context;
use meshslam_console::config::{AuthConfig, ConsoleConfig};
use meshslam_console::{Feeder, RunOptions, Running, start_fed};

use super::engine::{ConsoleTap, MISSION};

/// A console serving the UI on its own small runtime.
pub struct ServedConsole {
    runtime: tokio::runtime::Runtime,
    running: Running,
    feeder: Feeder,
}

impl std::fmt::Debug for ServedConsole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServedConsole")
            .field("http_addr", &self.running.http_addr)
            .finish_non_exhaustive()
    }
}

/// Starts the console's web UI on `addr` (`host:port`; port 0 picks a free one).
pub fn serve(addr: &str, what: String) -> anyhow::Result<ServedConsole> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("console")
        .enable_all()
        .build()
        .context("console runtime")?;
    let config = ConsoleConfig {
        mission: MISSION.to_owned(),
        http_listen: addr.to_owned(),
        // Watching needs no login; nobody can log in (no password), so nobody commands.
        auth: AuthConfig {
            read_only_view: true,
            ..AuthConfig::default()
        },
        ..ConsoleConfig::default()
    };
    let (running, feeder) = runtime
        .block_on(start_fed(config, RunOptions::default(), what))
        .with_context(|| format!("console on {addr}"))?;
    Ok(ServedConsole {
        runtime,
        running,
        feeder,
    })
}

impl ServedConsole {
    pub fn http_addr(&self) -> std::net::SocketAddr {
        self.running.http_addr
    }

    pub fn url(&self) -> String {
        format!("http://{}/", self.running.http_addr)
    }

    /// What the engine calls with every message that reaches the console node.
    pub fn tap(&self) -> ConsoleTap {
        let feeder = self.feeder.clone();
        ConsoleTap(Box::new(move |key, bytes| {
            // A full queue drops the sample (counted by the console), as on the mesh.
            let _ = feeder.offer(key, bytes);
        }))
    }

    /// Stops serving (open browser streams end).
    pub fn stop(self) -> anyhow::Result<()> {
        let ServedConsole {
            runtime, running, ..
        } = self;
        runtime
            .block_on(running.stop())
            .context("stopping the console")
    }
}
