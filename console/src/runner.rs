//! Starting and stopping the console: mesh session, ingest task, HTTP server.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use meshslam_agent::clock::{Clock, SystemClock};
use meshslam_relay::error::{ConfigError, RunError};
use meshslam_relay::mesh::{MeshMode, open_session};
use meshslam_wire::{MissionId, NodeId, keys};
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use tracing::{info, warn};

use crate::auth::Auth;
use crate::config::ConsoleConfig;
use crate::http::{App, router};
use crate::mesh::{self, CommandSender, IngestCounters};
use crate::state::MissionState;

/// What the caller injects.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub clock: Arc<dyn Clock>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            clock: Arc::new(SystemClock),
        }
    }
}

/// A started console.
#[derive(Debug)]
pub struct Running {
    /// Where the web UI is served (the bound port when the config said 0).
    pub http_addr: SocketAddr,
    pub state: Arc<Mutex<MissionState>>,
    pub counters: Arc<IngestCounters>,
    stop: Option<oneshot::Sender<()>>,
    server: JoinHandle<Result<(), RunError>>,
}

impl Running {
    /// Stops the console and waits for it.
    pub async fn stop(mut self) -> Result<(), RunError> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        match self.server.await {
            Ok(r) => r,
            Err(err) => Err(RunError::Zenoh {
                context: "console task",
                reason: err.to_string(),
            }),
        }
    }
}

/// Joins the mesh, binds the web UI and runs in the background until [`Running::stop`].
pub async fn start(config: ConsoleConfig, options: RunOptions) -> Result<Running, RunError> {
    config.validate()?;
    let mission = MissionId::new(&config.mission)
        .map_err(|e| ConfigError::invalid("mission", e.to_string()))?;
    let http_addr = config.http_addr()?;
    let listener = tokio::net::TcpListener::bind(http_addr)
        .await
        .map_err(|e| {
            ConfigError::invalid("http_listen", format!("cannot listen on {http_addr}: {e}"))
        })?;
    let http_addr = listener
        .local_addr()
        .map_err(|e| ConfigError::invalid("http_listen", e.to_string()))?;
    let region = format!("console-{}", config.console_id);
    let session = open_session(&config.mesh, MeshMode::Client, &region).await?;
    let me = NodeId::Console(config.console_id);
    let token = session
        .liveliness()
        .declare_token(keys::alive(&mission, me))
        .await
        .map_err(|e| RunError::zenoh("declare liveliness token", e))?;

    let state = Arc::new(Mutex::new(MissionState::new(config.ui)));
    let counters = Arc::new(IngestCounters::default());
    let (tx, rx) = mpsc::channel(config.ingest_queue);
    let subscriptions = mesh::subscribe(&session, &mission, &tx, &counters).await?;
    drop(tx);
    let ingest = tokio::spawn(mesh::ingest_task(
        rx,
        state.clone(),
        options.clock.clone(),
        counters.clone(),
    ));
    let ticker_state = state.clone();
    let ticker_clock = options.clock.clone();
    let ticker = tokio::spawn(async move {
        let mut interval = tokio::time::interval(Duration::from_millis(500));
        loop {
            interval.tick().await;
            match ticker_state.lock() {
                Ok(mut s) => s.tick(ticker_clock.now_ns()),
                Err(_) => return,
            }
        }
    });

    let app = Arc::new(App {
        auth: Mutex::new(Auth::new(
            config.auth.clone(),
            config.teleop.max_commands_per_s,
        )),
        state: state.clone(),
        commands: Arc::new(CommandSender::new(
            session.clone(),
            mission.clone(),
            me,
            options.clock.clone(),
        )),
        teleop: config.teleop,
        update_period: Duration::from_millis(config.ui.update_period_ms),
    });
    if config.auth.password_hash.is_empty() {
        warn!(
            "auth.password_hash is empty: nobody can log in, so this console cannot command robots"
        );
    }
    info!(%http_addr, %mission, "console up: open http://{http_addr}/");
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let service = router(app).into_make_service_with_connect_info::<SocketAddr>();
    let server = tokio::spawn(async move {
        let served = axum::serve(listener, service)
            .with_graceful_shutdown(async {
                let _ = stop_rx.await;
            })
            .await;
        ticker.abort();
        drop(subscriptions);
        ingest.abort();
        if let Err(err) = token.undeclare().await {
            warn!(%err, "undeclaring the liveliness token failed");
        }
        if let Err(err) = session.close().await {
            warn!(%err, "closing the Zenoh session failed");
        }
        served.map_err(|e| RunError::Zenoh {
            context: "http server",
            reason: e.to_string(),
        })
    });
    Ok(Running {
        http_addr,
        state,
        counters,
        stop: Some(stop_tx),
        server,
    })
}

/// Runs the console until `shutdown` resolves.
pub async fn run(
    config: ConsoleConfig,
    options: RunOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), RunError> {
    let running = start(config, options).await?;
    shutdown.await;
    running.stop().await
}
