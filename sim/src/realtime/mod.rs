//! The real-time mission (`meshslam-sim mission --realtime`): the lockstep engine's world,
//! robots, sensors and radio model ([`Engine::step_external`]), paced by the wall clock,
//! with real agents.
//!
//! - Agents: `meshslam_agent::run` tasks in this process, one per robot, each with its own
//!   mesh session ([`mesh`]) and its own sensor-bus session (`[drive] kind = "bus"`).
//! - Sensor bus ([`bus`]): the simulator's router session publishes every robot's
//!   [`SensorFrame`](meshslam_wire::SensorFrame) each tick and applies the newest
//!   [`MotionRequest`](meshslam_wire::MotionRequest) of each robot (standing still when its
//!   agent is silent for [`RealtimeOptions::motion_timeout_ms`]).
//! - Mesh: every robot-robot and robot-console link goes through one proxy of the
//!   userspace forwarder, which the radio model sets every tick. The standing relay of the
//!   lockstep mission has a radio position but no session here, and robot 1 runs as a
//!   peer (not a router): in real time the mesh is the full mesh of peers.
//! - Clock: [`MissionClock`] on an injected base clock, shared with the agents. The
//!   simulator waits until every agent has answered on the bus, starts the clock, then
//!   runs tick `k` at mission time `k · tick`; how late each tick started is the tick lag
//!   ([`TickLag`]), reported with the mission.
//! - Radio: each robot's frame carries what its radio reports of its links (this tick's
//!   up links to robots and the console), so the agents' statuses give the console the
//!   mesh topology as in lockstep.
//! - At the end the agents stop and hand their nodes back (`RunOptions::node_slot`), so
//!   the mission is scored by the same [`report::build`] as in lockstep; the scenario
//!   player (kills, restarts) is lockstep-only.

pub mod bus;
pub mod clock;
pub mod frame;
mod local;
pub mod mesh;

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use meshslam_agent::clock::Clock;
use meshslam_agent::config::{AgentConfig, DriveConfig, DriveKind, TeleopConfig};
use meshslam_agent::{NodeSlot, StatsSnapshot};
use meshslam_wire::{MissionId, NodeId};
use serde::Serialize;
use tracing::{info, warn};

use crate::mission::engine::Engine;
use crate::mission::{MissionArgs, Outcome, engine_config, finish, load_world, report};
use bus::{BusServer, BusStats};
pub use clock::{MissionClock, MonotonicClock};
use local::InProcess;

/// Knobs of the real-time mission besides the mission's own arguments.
#[derive(Debug, Clone)]
pub struct RealtimeOptions {
    /// Where the sensor bus listens.
    pub bus_listen: String,
    /// A robot whose agent is silent this long stands still.
    pub motion_timeout_ms: u64,
    /// How long the agents get to answer on the bus before the mission starts.
    pub ready_timeout: Duration,
    /// How long the agents get to stop at the end.
    pub stop_timeout: Duration,
    /// The agents are separate processes (containers, robots' computers) that dial the
    /// bus; the simulator starts none, wires no mesh and scores only what it sees itself.
    pub external_agents: bool,
    /// Write the radio model's link table here every [`Self::links_every`]
    /// ([`crate::impair::feed`]; `impair-follow` applies it to the real mesh).
    pub links_out: Option<std::path::PathBuf>,
    pub links_every: Duration,
}

impl Default for RealtimeOptions {
    fn default() -> Self {
        Self {
            bus_listen: "tcp/127.0.0.1:0".into(),
            motion_timeout_ms: 500,
            ready_timeout: Duration::from_secs(60),
            stop_timeout: Duration::from_secs(30),
            external_agents: false,
            links_out: None,
            links_every: Duration::from_millis(500),
        }
    }
}

/// How far behind real time the ticks started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TickLag {
    pub ticks: u64,
    pub max_ms: f64,
    pub mean_ms: f64,
    /// Ticks that started more than one tick late.
    pub late_ticks: u64,
}

#[derive(Debug, Default)]
struct LagMeter {
    ticks: u64,
    sum_ns: u128,
    max_ns: u64,
    late: u64,
}

impl LagMeter {
    fn add(&mut self, lag_ns: u64, tick_ns: u64) {
        self.ticks += 1;
        self.sum_ns += u128::from(lag_ns);
        self.max_ns = self.max_ns.max(lag_ns);
        if lag_ns > tick_ns {
            self.late += 1;
        }
    }

    #[allow(clippy::cast_precision_loss)]
    fn report(&self) -> TickLag {
        TickLag {
            ticks: self.ticks,
            max_ms: self.max_ns as f64 * 1e-6,
            mean_ms: if self.ticks == 0 {
                0.0
            } else {
                self.sum_ns as f64 / self.ticks as f64 * 1e-6
            },
            late_ticks: self.late,
        }
    }
}

/// Writes the link table every `every` of mission time; a failed write warns (once per
/// distinct error) and the next one is tried on time.
struct FeedWriter {
    path: std::path::PathBuf,
    every_ticks: u64,
    seq: u64,
    last_error: Option<String>,
}

impl FeedWriter {
    fn new(path: std::path::PathBuf, every: Duration, tick_ns: u64) -> Self {
        let every_ns = u64::try_from(every.as_nanos()).unwrap_or(u64::MAX);
        Self {
            path,
            every_ticks: (every_ns / tick_ns.max(1)).max(1),
            seq: 0,
            last_error: None,
        }
    }

    fn tick(&mut self, engine: &Engine, k: u64) {
        if !k.is_multiple_of(self.every_ticks) {
            return;
        }
        let Some(feed) = engine.link_feed(self.seq) else {
            return;
        };
        match feed.write_atomic(&self.path) {
            Ok(()) => {
                self.seq += 1;
                if self.last_error.take().is_some() {
                    info!(path = %self.path.display(), "link feed written again");
                }
            }
            Err(e) => {
                let text = e.to_string();
                if self.last_error.as_deref() != Some(&text) {
                    warn!("{text}: the mesh's kernel impairment is not updated");
                    self.last_error = Some(text);
                }
            }
        }
    }
}

/// What only the real-time run measures (in the report's `realtime` section).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RealtimeStats {
    pub tick_lag: TickLag,
    pub bus: BusStats,
    /// Bytes the impairment forwarder carried between the mesh sessions.
    pub mesh_bytes_forwarded: u64,
    /// Console messages dropped on a full inbox.
    pub console_dropped: u64,
    /// Per robot: frames its bus drive took, malformed frames, motion requests sent.
    pub agents: Vec<AgentBusReport>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgentBusReport {
    pub name: String,
    pub published_scans: u64,
    pub published_poses: u64,
    pub publish_errors: u64,
    /// Whether the agent stopped cleanly and handed its node back.
    pub stopped_cleanly: bool,
}

struct RunningAgent {
    name: String,
    slot: NodeSlot,
    task: tokio::task::JoinHandle<Result<StatsSnapshot, meshslam_agent::AgentError>>,
}

/// The agent configuration of robot `i` in the real-time mission.
fn agent_config(
    engine: &Engine,
    mission: &MissionId,
    i: usize,
    bus_endpoints: &[String],
    mesh: &mesh::WiredNode,
) -> AgentConfig {
    let cfg = &engine.config;
    let r = &engine.robots[i];
    let laser = cfg.laser.robot_from_laser;
    #[allow(clippy::cast_precision_loss)]
    let step_hz = 1e9 / cfg.tick_ns as f64;
    AgentConfig {
        robot_id: r.id.0,
        mission: mission.as_str().to_owned(),
        may_be_master: r.options.may_be_master,
        // Peers only: see the module docs.
        carries_relay: false,
        explore_at_start: r.options.explore_at_start,
        rates: r.options.rates,
        drive: DriveConfig {
            kind: DriveKind::Bus,
            seed: r.options.seed,
            step_hz,
            bus_connect: bus_endpoints.to_vec(),
            bus_stale_ms: 500,
            bus_robot_from_laser: [laser.x_m, laser.y_m, laser.theta_rad],
            ..DriveConfig::default()
        },
        teleop: TeleopConfig {
            max_speed_mps: r.options.teleop.max_speed_mps,
            max_turn_radps: r.options.teleop.max_turn_radps,
            max_horizon_ms: r.options.teleop.max_horizon_ns / 1_000_000,
        },
        mesh: mesh.mesh_config(),
        ..AgentConfig::default()
    }
}

/// Runs the real-time mission on `base` (the wall clock) and scores it.
pub async fn simulate(
    args: &MissionArgs,
    options: &RealtimeOptions,
    base: Arc<dyn Clock>,
) -> anyhow::Result<Outcome> {
    let config = engine_config(args)?;
    anyhow::ensure!(
        config.scenario.is_none(),
        "--scenario is lockstep-only (the real-time mission has no kill/restart player)"
    );
    let site = load_world(&args.world)?;
    let mut engine = Engine::new(config, site)?;
    // The agents run as real agents: the engine keeps only bodies, sensors and radio.
    for r in &mut engine.robots {
        r.node = None;
    }
    let n = engine.robots.len();
    let mission =
        MissionId::new(&args.mission).with_context(|| format!("--mission {:?}", args.mission))?;
    let clock = Arc::new(MissionClock::new(base.clone()));
    let mut bus = BusServer::open(
        &options.bus_listen,
        &mission,
        engine.config.robots,
        clock.clone(),
    )
    .await?;
    let bus_endpoints = bus.endpoints().await;
    anyhow::ensure!(!bus_endpoints.is_empty(), "the sensor bus listens nowhere");

    let mut local = if options.external_agents {
        info!(robots = n, bus = ?bus_endpoints, "waiting for the agents (separate processes) on the sensor bus");
        None
    } else {
        let agent_clock: Arc<dyn Clock> = clock.clone();
        Some(InProcess::start(&mut engine, args, &bus_endpoints, &mission, &agent_clock).await?)
    };

    // Every agent answers on the bus before the clock starts.
    let deadline = Instant::now() + options.ready_timeout;
    while !bus.heard_all() {
        let failed = if let Some(a) = local.as_ref().and_then(InProcess::stopped_agent) {
            Some(anyhow::anyhow!(
                "agent {a} stopped before the mission started"
            ))
        } else if Instant::now() >= deadline {
            Some(anyhow::anyhow!(
                "agents not on the sensor bus within {:?}: heard robots {:?} of {n}",
                options.ready_timeout,
                bus.heard_robots()
            ))
        } else {
            None
        };
        if let Some(err) = failed {
            // Stop the other agents before the runtime goes (a task cut off by the
            // runtime's shutdown panicked in its timers and hid this error).
            if let Some(local) = local.take() {
                let _ = local.stop(&mut engine, options.stop_timeout).await;
            }
            bus.close().await;
            return Err(err);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    info!(robots = n, bus = ?bus_endpoints, "every agent is on the sensor bus: mission starts");
    clock.start();
    let started = Instant::now();
    let tick_ns = engine.config.tick_ns;
    let timeout_ns = options.motion_timeout_ms.saturating_mul(1_000_000);
    let mut lag = LagMeter::default();
    let mut feed = options
        .links_out
        .as_ref()
        .map(|p| FeedWriter::new(p.clone(), options.links_every, tick_ns));
    while !engine.finished() {
        let target_ns = engine.now_ns();
        let now_ns = clock.now_ns();
        if now_ns < target_ns {
            tokio::time::sleep(Duration::from_nanos(target_ns - now_ns)).await;
        }
        let now_ns = clock.now_ns();
        lag.add(now_ns.saturating_sub(target_ns), tick_ns);
        let commands = bus.commands(now_ns, timeout_ns);
        let k = engine.tick;
        let mut inputs = engine.step_external(&commands)?;
        for (i, input) in inputs.iter_mut().enumerate() {
            // The relays have a radio position but no session here (module docs): a
            // robot's radio reports only the links the mesh really has.
            if let Some(links) = &mut input.radio_links {
                links.retain(|l| !matches!(l.peer, NodeId::Relay(_)));
            }
            let battery = frame::battery_pct(target_ns, engine.robots[i].drive.distance_m());
            match frame::frame_of(k, input, battery) {
                Ok(f) => bus.publish(i, f, target_ns).await,
                Err(err) => warn!(robot = i + 1, %err, "sensor frame not encodable"),
            }
        }
        if let Some(local) = &mut local {
            local.tick(&mut engine).await?;
        }
        if let Some(feed) = &mut feed {
            tokio::task::block_in_place(|| feed.tick(&engine, k));
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    let (mesh_bytes_forwarded, console_dropped, agents) = match local {
        Some(local) => local.stop(&mut engine, options.stop_timeout).await,
        None => (0, 0, Vec::new()),
    };
    let realtime = RealtimeStats {
        tick_lag: lag.report(),
        bus: bus.stats(),
        mesh_bytes_forwarded,
        console_dropped,
        agents,
    };
    bus.close().await;

    let (mut report, artifacts) = report::build(&engine, None)?;
    report.realtime = Some(realtime);
    finish(engine, report, &artifacts, wall_s, args)
}

/// `meshslam-sim mission --realtime`: its own multi-threaded runtime, then [`simulate`].
pub fn run_blocking(args: &MissionArgs) -> anyhow::Result<Outcome> {
    let workers = std::thread::available_parallelism()
        .map_or(4, std::num::NonZero::get)
        .max(4);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(workers)
        .enable_all()
        .build()
        .context("start the async runtime")?;
    let options = RealtimeOptions {
        bus_listen: args.bus_listen.clone(),
        external_agents: args.external_agents,
        links_out: args.links_out.clone(),
        ready_timeout: Duration::from_secs_f64(args.bus_ready_timeout_s.max(0.0)),
        ..RealtimeOptions::default()
    };
    runtime.block_on(simulate(args, &options, Arc::new(MonotonicClock::new())))
}
