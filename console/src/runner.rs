//! Starting and stopping the console: mesh session (or a recording to replay), ingest task,
//! HTTP server, Foxglove bridge.

use std::collections::BTreeMap;
use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use meshslam_agent::clock::{Clock, SystemClock};
use meshslam_relay::error::{ConfigError, RunError};
use meshslam_relay::mesh::{MeshMode, open_session};
use meshslam_wire::keys::Topic;
use meshslam_wire::{MapMark, MissionId, NodeId, keys};
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use tracing::{info, warn};

use crate::auth::Auth;
use crate::config::ConsoleConfig;
use crate::error::ConsoleError;
use crate::foxglove_bridge::Bridge;
use crate::http::{App, router};
use crate::mesh::{self, CommandSender, Inbound, IngestCounters, IngestSinks};
use crate::record::{Recorder, Recording};
use crate::sampling::{self, SamplePacing, Sampled, ScanDemand};
use crate::state::MissionState;

/// How often this console's live map marks are published again.
const MARK_REPUBLISH: Duration = Duration::from_secs(5);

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
    /// Where the Foxglove WebSocket server listens, when enabled.
    pub foxglove_addr: Option<SocketAddr>,
    pub state: Arc<Mutex<MissionState>>,
    pub counters: Arc<IngestCounters>,
    /// Who wants raw scans, and how many subscription windows were opened.
    pub scans: Arc<ScanDemand>,
    /// Replay only: resolves when every recorded sample has been applied.
    pub replay_done: Option<oneshot::Receiver<()>>,
    stop: Option<oneshot::Sender<()>>,
    server: JoinHandle<Result<(), ConsoleError>>,
}

impl Running {
    /// Stops the console and waits for it (the recording, if any, is finished).
    pub async fn stop(mut self) -> Result<(), ConsoleError> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        match self.server.await {
            Ok(r) => r,
            Err(err) => Err(ConsoleError::Task {
                what: "server",
                reason: err.to_string(),
            }),
        }
    }
}

/// The state's clock while replaying: the log time of the last applied sample, so
/// "last seen" and "lost" are judged in recorded time and the end of the recording is a
/// frozen picture rather than every robot going lost.
#[derive(Debug, Default)]
struct ReplayClock {
    now_ns: AtomicU64,
}

impl Clock for ReplayClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::SeqCst)
    }
}

/// Where the console's picture comes from.
enum Source {
    Mesh,
    Replay {
        recording: Recording,
        speed: f64,
    },
    /// Mesh samples handed over by the embedding program ([`start_fed`]).
    Fed {
        what: String,
        rx: mpsc::Receiver<Inbound>,
    },
}

/// Hands mesh samples (key expression and encoded envelope, as Zenoh would deliver them)
/// to a console started with [`start_fed`]. Never blocks: when the console's bounded
/// ingest queue is full the sample is dropped and counted, as on the mesh.
#[derive(Debug, Clone)]
pub struct Feeder {
    tx: mpsc::Sender<Inbound>,
    counters: Arc<IngestCounters>,
}

impl Feeder {
    /// Offers one sample; false when it was dropped (queue full, or the console stopped).
    pub fn offer(&self, key: &str, bytes: &[u8]) -> bool {
        let inbound = Inbound::Data {
            key: key.to_owned(),
            bytes: bytes.to_vec(),
        };
        let ok = self.tx.try_send(inbound).is_ok();
        if !ok {
            self.counters
                .dropped_queue_full
                .fetch_add(1, Ordering::Relaxed);
        }
        ok
    }
}

/// A console that is not on the mesh and shows what the embedding program feeds it: the
/// simulator's lockstep mission serves the operator's UI this way while it runs. `what`
/// names the source in the UI and in the answer to commands, which it cannot send.
pub async fn start_fed(
    config: ConsoleConfig,
    options: RunOptions,
    what: String,
) -> Result<(Running, Feeder), ConsoleError> {
    if !config.record.is_empty() {
        return Err(ConfigError::invalid(
            "record",
            "a fed console does not record (record the mesh with a live console)",
        )
        .into());
    }
    let (tx, rx) = mpsc::channel(config.ingest_queue);
    let running = start_with(config, options, Source::Fed { what, rx }).await?;
    let feeder = Feeder {
        tx,
        counters: running.counters.clone(),
    };
    Ok((running, feeder))
}

/// What feeds the state: the mesh session and its ingest task, or a replay task.
struct Feed {
    session: Option<zenoh::Session>,
    token: Option<zenoh::liveliness::LivelinessToken>,
    subscriptions: Option<mesh::Subscriptions>,
    ingest: JoinHandle<Result<(), ConsoleError>>,
    /// The sampled subscriptions' tasks (scans, poses) and their stop signal (live only).
    sampled: Option<(Vec<JoinHandle<()>>, tokio::sync::watch::Sender<bool>)>,
    /// The clock the state's times are in.
    state_clock: Arc<dyn Clock>,
}

/// Joins the mesh, binds the web UI and runs in the background until [`Running::stop`].
pub async fn start(config: ConsoleConfig, options: RunOptions) -> Result<Running, ConsoleError> {
    start_with(config, options, Source::Mesh).await
}

/// Replays the MCAP recording `path` (made with `--record`) into a console that is not on
/// the mesh: the web UI and the Foxglove server show the recorded mission. `speed` 1 plays
/// at the recorded pace, 0 applies everything at once.
pub async fn start_replay(
    config: ConsoleConfig,
    options: RunOptions,
    path: PathBuf,
    speed: f64,
) -> Result<Running, ConsoleError> {
    if !(speed.is_finite() && speed >= 0.0) {
        return Err(ConfigError::invalid("--speed", format!("{speed} is not >= 0")).into());
    }
    if !config.record.is_empty() {
        return Err(ConfigError::invalid(
            "record",
            "cannot record while replaying (copy the recording instead)",
        )
        .into());
    }
    let recording = tokio::task::spawn_blocking(move || Recording::read(&path))
        .await
        .map_err(|e| ConsoleError::Task {
            what: "replay reader",
            reason: e.to_string(),
        })??;
    let (first, last) = recording.time_range_ns();
    info!(
        path = %recording.path.display(),
        samples = recording.samples.len(),
        seconds = (last - first) as f64 * 1e-9,
        skipped = recording.skipped_foreign,
        "replaying a recording"
    );
    start_with(config, options, Source::Replay { recording, speed }).await
}

/// The ingest task of a live or fed console: applies what `rx` brings to the state until
/// the returned sender says stop.
fn spawn_ingest(
    rx: mpsc::Receiver<Inbound>,
    state: &Arc<Mutex<MissionState>>,
    options: &RunOptions,
    counters: &Arc<IngestCounters>,
    sinks: IngestSinks,
) -> (JoinHandle<Result<(), ConsoleError>>, oneshot::Sender<()>) {
    let (stop_tx, stop_rx) = oneshot::channel();
    let ingest = tokio::spawn(mesh::ingest_task(
        rx,
        state.clone(),
        options.clock.clone(),
        counters.clone(),
        sinks,
        stop_rx,
    ));
    (ingest, stop_tx)
}

async fn start_with(
    config: ConsoleConfig,
    options: RunOptions,
    source: Source,
) -> Result<Running, ConsoleError> {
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
    let foxglove = match config.foxglove_addr()? {
        Some(addr) => Some(Bridge::start(addr).await?),
        None => None,
    };
    let state = Arc::new(Mutex::new(MissionState::new(config.ui)));
    let counters = Arc::new(IngestCounters::default());
    let me = NodeId::Console(config.console_id);
    let recording = !config.record.is_empty();
    let scan_demand = Arc::new(ScanDemand::new(foxglove.is_some() || recording));

    // The mesh (live) or the recording (replay) feeds the state.
    let mut replay_done = None;
    let mut ingest_stop: Option<oneshot::Sender<()>> = None;
    let replay_of: Option<String>;
    let Feed {
        session,
        token,
        subscriptions,
        ingest,
        sampled,
        state_clock,
    } = match source {
        Source::Mesh => {
            replay_of = None;
            let recorder = if config.record.is_empty() {
                None
            } else {
                let mut metadata = BTreeMap::new();
                metadata.insert("mission".to_owned(), config.mission.clone());
                metadata.insert("console_id".to_owned(), config.console_id.to_string());
                Some(Recorder::create(Path::new(&config.record), metadata)?)
            };
            let region = format!("console-{}", config.console_id);
            let session = open_session(&config.mesh, MeshMode::Client, &region).await?;
            let token = session
                .liveliness()
                .declare_token(keys::alive(&mission, me))
                .await
                .map_err(|e| RunError::zenoh("declare liveliness token", e))?;
            let (tx, rx) = mpsc::channel(config.ingest_queue);
            let subscriptions = mesh::subscribe(&session, &mission, &tx, &counters).await?;
            let (sampled_stop, sampled_stopped) = tokio::sync::watch::channel(false);
            // Scans while someone wants them, poses always; each at its own rate.
            let sampled_tasks = [
                (
                    Sampled {
                        key: keys::all_robots(&mission, Topic::Scan),
                        is_scan: true,
                        pacing: SamplePacing::new(config.scan_rate_hz, recording),
                    },
                    scan_demand.clone(),
                ),
                (
                    Sampled {
                        key: keys::all_robots(&mission, Topic::Pose),
                        is_scan: false,
                        pacing: SamplePacing::new(config.pose_rate_hz, recording),
                    },
                    Arc::new(ScanDemand::new(true)),
                ),
            ]
            .into_iter()
            .map(|(what, demand)| {
                tokio::spawn(sampling::sampled_task(
                    session.clone(),
                    what,
                    tx.clone(),
                    counters.clone(),
                    state.clone(),
                    demand,
                    sampled_stopped.clone(),
                ))
            })
            .collect();
            drop(tx);
            let (ingest, stop) = spawn_ingest(
                rx,
                &state,
                &options,
                &counters,
                IngestSinks {
                    recorder,
                    foxglove: foxglove.clone(),
                },
            );
            ingest_stop = Some(stop);
            Feed {
                session: Some(session),
                token: Some(token),
                subscriptions: Some(subscriptions),
                ingest,
                sampled: Some((sampled_tasks, sampled_stop)),
                state_clock: options.clock.clone(),
            }
        }
        Source::Replay { recording, speed } => {
            replay_of = Some(recording.path.display().to_string());
            let clock = Arc::new(ReplayClock::default());
            let (done_tx, done_rx) = oneshot::channel();
            replay_done = Some(done_rx);
            let ingest = tokio::spawn(replay_task(
                recording,
                speed,
                state.clone(),
                clock.clone(),
                counters.clone(),
                IngestSinks {
                    recorder: None,
                    foxglove: foxglove.clone(),
                },
                done_tx,
            ));
            Feed {
                session: None,
                token: None,
                subscriptions: None,
                ingest,
                sampled: None,
                state_clock: clock,
            }
        }
        Source::Fed { what, rx } => {
            replay_of = Some(what);
            let (ingest, stop) = spawn_ingest(
                rx,
                &state,
                &options,
                &counters,
                IngestSinks {
                    recorder: None,
                    foxglove: foxglove.clone(),
                },
            );
            ingest_stop = Some(stop);
            Feed {
                session: None,
                token: None,
                subscriptions: None,
                ingest,
                sampled: None,
                state_clock: options.clock.clone(),
            }
        }
    };

    let ticker_state = state.clone();
    let ticker_clock = state_clock.clone();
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

    let commands = Arc::new(CommandSender::new(
        session.clone(),
        mission.clone(),
        me,
        options.clock.clone(),
    ));
    // This console's live marks go out again every few seconds, so robots that join (or
    // come back) later get them too.
    let republisher = session.as_ref().map(|_| {
        let state = state.clone();
        let commands = commands.clone();
        let me = me.to_string();
        tokio::spawn(async move {
            let mut interval = tokio::time::interval(MARK_REPUBLISH);
            interval.tick().await;
            loop {
                interval.tick().await;
                let marks: Vec<MapMark> = match state.lock() {
                    Ok(s) => s
                        .marks()
                        .filter(|m| m.by == me && !m.removed)
                        .filter_map(|m| m.to_wire())
                        .collect(),
                    Err(_) => return,
                };
                for mark in marks {
                    if let Err(err) = commands.send_mark(&mark).await {
                        warn!(id = mark.id, %err, "republishing a map mark failed");
                    }
                }
            }
        })
    });
    let (shutdown_tx, shutdown_rx) = tokio::sync::watch::channel(false);
    let app = Arc::new(App {
        auth: Mutex::new(Auth::new(
            config.auth.clone(),
            config.teleop.max_commands_per_s,
        )),
        state: state.clone(),
        commands,
        state_clock,
        teleop: config.teleop,
        update_period: Duration::from_millis(config.ui.update_period_ms),
        stream_budget_bytes_per_s: config.ui.stream_budget_bytes_per_s,
        replay_of,
        mission: config.mission.clone(),
        shutdown: shutdown_rx,
        mark_seq: std::sync::atomic::AtomicU32::new(0),
        scan_demand: scan_demand.clone(),
    });
    // (A replay or a fed console cannot command anyway.)
    if config.auth.password_hash.is_empty() && app.replay_of.is_none() {
        warn!(
            "auth.password_hash is empty: nobody can log in, so this console cannot command robots"
        );
    }
    info!(%http_addr, %mission, "console up: open http://{http_addr}/");
    let foxglove_addr = foxglove.as_ref().map(|b| b.addr);
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let service = router(app).into_make_service_with_connect_info::<SocketAddr>();
    let server = tokio::spawn(async move {
        let served = axum::serve(listener, service)
            .with_graceful_shutdown(async move {
                let _ = stop_rx.await;
                // End the browsers' event streams, or the graceful shutdown waits forever.
                let _ = shutdown_tx.send(true);
            })
            .await;
        ticker.abort();
        if let Some(task) = republisher {
            task.abort();
        }
        drop(subscriptions);
        if let Some((tasks, stop)) = sampled {
            let _ = stop.send(true);
            for task in tasks {
                if tokio::time::timeout(Duration::from_secs(5), task)
                    .await
                    .is_err()
                {
                    warn!("a sampled subscription task did not stop within 5 s");
                }
            }
        }
        // The ingest task applies what is queued, finishes the recording and returns.
        let ingested = if let Some(stop) = ingest_stop {
            let _ = stop.send(());
            match tokio::time::timeout(Duration::from_secs(10), ingest).await {
                Ok(Ok(r)) => r,
                Ok(Err(e)) => Err(ConsoleError::Task {
                    what: "ingest",
                    reason: e.to_string(),
                }),
                Err(_) => Err(ConsoleError::Task {
                    what: "ingest",
                    reason: "did not finish within 10 s of the stop".to_owned(),
                }),
            }
        } else {
            ingest.abort();
            Ok(())
        };
        if let Some(token) = token
            && let Err(err) = token.undeclare().await
        {
            warn!(%err, "undeclaring the liveliness token failed");
        }
        if let Some(session) = session
            && let Err(err) = session.close().await
        {
            warn!(%err, "closing the Zenoh session failed");
        }
        if let Some(bridge) = foxglove {
            bridge.stop().await;
        }
        served.map_err(|e| ConsoleError::Http {
            addr: http_addr.to_string(),
            reason: e.to_string(),
        })?;
        ingested
    });
    Ok(Running {
        http_addr,
        foxglove_addr,
        state,
        counters,
        scans: scan_demand,
        replay_done,
        stop: Some(stop_tx),
        server,
    })
}

/// Feeds a recording into the state at `speed` times the recorded pace.
async fn replay_task(
    recording: Recording,
    speed: f64,
    state: Arc<Mutex<MissionState>>,
    clock: Arc<ReplayClock>,
    counters: Arc<IngestCounters>,
    sinks: IngestSinks,
    done: oneshot::Sender<()>,
) -> Result<(), ConsoleError> {
    let (first_ns, _) = recording.time_range_ns();
    let started = Instant::now();
    let mut ingest = mesh::Ingest::new(state, counters, sinks);
    let path: PathBuf = recording.path.clone();
    let total = recording.samples.len();
    for (log_ns, inbound) in recording.samples {
        if speed > 0.0 {
            let offset_s = (log_ns - first_ns) as f64 * 1e-9 / speed;
            let due = started + Duration::from_secs_f64(offset_s);
            tokio::time::sleep_until(due.into()).await;
        }
        clock.now_ns.store(log_ns, Ordering::SeqCst);
        if !ingest.handle(&inbound, log_ns) {
            break;
        }
    }
    info!(path = %path.display(), samples = total, "replay finished: showing the recording's last state");
    let _ = done.send(());
    Ok(())
}

/// Runs the console until `shutdown` resolves.
pub async fn run(
    config: ConsoleConfig,
    options: RunOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ConsoleError> {
    let running = start(config, options).await?;
    shutdown.await;
    running.stop().await
}

/// Replays `path` until `shutdown` resolves (the UI keeps showing the final state).
pub async fn replay(
    config: ConsoleConfig,
    options: RunOptions,
    path: PathBuf,
    speed: f64,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ConsoleError> {
    let running = start_replay(config, options, path, speed).await?;
    shutdown.await;
    running.stop().await
}
