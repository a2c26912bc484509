//! The interim main job: a whole mesh in one process. One relay and N robot agents (each
//! its own Zenoh session on real 127.0.0.1 sockets, synthetic drives) plus an observer;
//! after the run, a table of what actually crossed the mesh.
//!
//! The robots only dial the relay and do not listen, so every message between them and to
//! the observer is routed by the relay (the relay's region gateway is what makes that
//! work; see docs/mesh.md).

pub mod observer;

use std::net::TcpListener;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use meshslam_agent::{AgentConfig, AgentStats, RunOptions, StatsSnapshot};
use meshslam_relay::RelayConfig;
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use meshslam_wire::MissionId;
use tokio::sync::watch;

use observer::{Observed, quantile};

/// `meshslam-sim` with no subcommand (and `meshslam-sim mission`).
#[derive(Debug, Clone, clap::Args)]
pub struct MissionArgs {
    /// Number of robots.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(1..=32))]
    pub robots: u16,
    /// Mission length in seconds.
    #[arg(long = "duration", value_name = "SECONDS", default_value_t = 20)]
    pub duration_s: u64,
    /// Seed of the synthetic drives.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl Default for MissionArgs {
    fn default() -> Self {
        Self {
            robots: 3,
            duration_s: 20,
            seed: 1,
        }
    }
}

const MISSION: &str = "sim";

fn free_port() -> anyhow::Result<u16> {
    let listener = TcpListener::bind("127.0.0.1:0").context("bind 127.0.0.1:0")?;
    Ok(listener.local_addr()?.port())
}

/// Runs the mission, prints the summary, and fails unless it ran cleanly (see
/// [`MissionReport::check`]).
pub fn run(args: &MissionArgs) -> anyhow::Result<()> {
    let report = simulate(args)?;
    print_summary(&report);
    report.check()
}

/// Runs the mission and returns what happened, printing nothing but the progress bar.
pub fn simulate(args: &MissionArgs) -> anyhow::Result<MissionReport> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("mission-rt")
        .build()
        .context("start the async runtime")?;
    runtime.block_on(run_async(args))
}

/// What one agent did, from its own counters.
#[derive(Debug)]
pub struct AgentOutcome {
    pub robot: u16,
    pub stats: Arc<AgentStats>,
    /// The final counters, or `None` when the agent failed (the error was printed).
    pub result: Option<StatsSnapshot>,
}

/// Everything a mission run measured.
#[derive(Debug)]
pub struct MissionReport {
    pub args: MissionArgs,
    pub elapsed_s: f64,
    pub observed: Observed,
    pub agents: Vec<AgentOutcome>,
}

impl MissionReport {
    /// Poses robot `listener` received from robot `speaker`.
    pub fn poses_heard(&self, listener: u16, speaker: u16) -> u64 {
        self.agents
            .iter()
            .find(|o| o.robot == listener)
            .and_then(|o| {
                o.stats.peer(
                    meshslam_wire::RobotId(speaker),
                    meshslam_wire::keys::Topic::Pose,
                )
            })
            .map_or(0, |p| p.messages)
    }

    /// A clean run: every agent stopped cleanly, the observer got poses from every robot,
    /// every robot got poses from every other one, and nobody saw a malformed message.
    pub fn check(&self) -> anyhow::Result<()> {
        for o in &self.agents {
            let Some(snap) = &o.result else {
                anyhow::bail!(
                    "robot {}: the agent did not run cleanly (see above)",
                    o.robot
                );
            };
            anyhow::ensure!(
                snap.malformed == 0,
                "robot {}: {} malformed messages from its peers",
                o.robot,
                snap.malformed
            );
            let seen = self.observed.robots.get(&o.robot);
            anyhow::ensure!(
                seen.is_some_and(|r| r.poses > 0 && r.malformed == 0),
                "robot {}: the observer got no (valid) poses from it",
                o.robot
            );
            for other in self.agents.iter().filter(|a| a.robot != o.robot) {
                anyhow::ensure!(
                    self.poses_heard(o.robot, other.robot) > 0,
                    "robot {} got no pose from robot {}",
                    o.robot,
                    other.robot
                );
            }
        }
        Ok(())
    }
}

#[allow(clippy::too_many_lines)]
async fn run_async(args: &MissionArgs) -> anyhow::Result<MissionReport> {
    let mission = MissionId::new(MISSION)?;
    let relay_port = free_port()?;
    let relay_endpoint = format!("tcp/127.0.0.1:{relay_port}");
    let (stop_tx, stop_rx) = watch::channel(false);
    let stopped = |mut rx: watch::Receiver<bool>| async move {
        // Resolves when told to stop (or when the sender is gone).
        let _ = rx.wait_for(|s| *s).await;
    };

    let relay_config = RelayConfig {
        relay_id: 1,
        mission: MISSION.to_owned(),
        mesh: MeshConfig {
            listen: vec![relay_endpoint.clone()],
            connect_timeout_ms: 0,
            ..MeshConfig::default()
        },
        ..RelayConfig::default()
    };
    let relay_task = tokio::spawn(meshslam_relay::run(relay_config, stopped(stop_rx.clone())));

    // The observer dials the relay as a client; retry while the relay comes up.
    let observer_mesh = MeshConfig {
        connect: vec![relay_endpoint.clone()],
        connect_timeout_ms: 3_000,
        ..MeshConfig::default()
    };
    let observer = open_session(&observer_mesh, MeshMode::Client, "observer")
        .await
        .with_context(|| format!("observer cannot reach the relay at {relay_endpoint}"))?;
    let observed = Arc::new(Mutex::new(Observed::default()));
    let subs = observer::subscribe(&observer, &mission, &observed).await?;

    let mut agents = Vec::new();
    for robot in 1..=args.robots {
        let mut config = AgentConfig {
            robot_id: robot,
            mission: MISSION.to_owned(),
            ..AgentConfig::default()
        };
        config.drive.seed = args.seed;
        config.mesh = MeshConfig {
            listen: Vec::new(),
            connect: vec![relay_endpoint.clone()],
            ..MeshConfig::default()
        };
        let stats = Arc::new(AgentStats::default());
        let options = RunOptions {
            stats: stats.clone(),
            ..RunOptions::default()
        };
        let task = tokio::spawn(meshslam_agent::run(
            config,
            options,
            stopped(stop_rx.clone()),
        ));
        agents.push((robot, stats, task));
    }

    let bar = ProgressBar::new(args.duration_s);
    bar.set_style(
        ProgressStyle::with_template("{spinner} mission [{bar:30}] {pos}/{len} s  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    while started.elapsed() < Duration::from_secs(args.duration_s) {
        tick.tick().await;
        // A failed agent ends the mission early: report what we have.
        if agents.iter().any(|(_, _, t)| t.is_finished()) {
            bar.println("an agent stopped early; ending the mission");
            break;
        }
        let (msgs, robots_heard) = observed.lock().map_or((0, 0), |o| {
            let msgs: u64 = o
                .robots
                .values()
                .map(|r| r.poses + r.scans + r.odom + r.gyro + r.status)
                .sum();
            (msgs, o.robots.len())
        });
        bar.set_position(started.elapsed().as_secs());
        bar.set_message(format!(
            "{robots_heard}/{} robots heard, {msgs} messages",
            args.robots
        ));
    }
    bar.finish_and_clear();
    let elapsed_s = started.elapsed().as_secs_f64();

    let _ = stop_tx.send(true);
    let mut outcomes = Vec::new();
    for (robot, stats, task) in agents {
        let result = match tokio::time::timeout(Duration::from_secs(10), task).await {
            Ok(Ok(Ok(snapshot))) => Some(snapshot),
            Ok(Ok(Err(err))) => {
                eprintln!("robot {robot}: agent failed: {err}");
                None
            }
            Ok(Err(err)) => {
                eprintln!("robot {robot}: agent task failed: {err}");
                None
            }
            Err(_) => {
                eprintln!("robot {robot}: agent did not stop within 10 s");
                None
            }
        };
        outcomes.push(AgentOutcome {
            robot,
            stats,
            result,
        });
    }
    drop(subs);
    if let Err(err) = observer.close().await {
        eprintln!("observer close: {err}");
    }
    match tokio::time::timeout(Duration::from_secs(10), relay_task).await {
        Ok(Ok(Ok(()))) => {}
        Ok(Ok(Err(err))) => eprintln!("relay failed: {err}"),
        Ok(Err(err)) => eprintln!("relay task failed: {err}"),
        Err(_) => eprintln!("relay did not stop within 10 s"),
    }

    let observed = std::mem::take(
        &mut *observed
            .lock()
            .map_err(|_| anyhow::anyhow!("observer state poisoned"))?,
    );
    Ok(MissionReport {
        args: args.clone(),
        elapsed_s,
        observed,
        agents: outcomes,
    })
}

/// Prints the mission's tables.
#[allow(clippy::cast_precision_loss)]
pub fn print_summary(report: &MissionReport) {
    let MissionReport {
        args,
        elapsed_s,
        observed,
        agents: outcomes,
    } = report;
    let elapsed_s = *elapsed_s;
    println!(
        "mission: {} robots, synthetic drives (seed {}), one relay, {:.1} s on 127.0.0.1; \
         every robot reaches the observer only through the relay",
        args.robots, args.seed, elapsed_s
    );
    println!();
    println!(
        "{:>5} | {:>6} {:>6} {:>6} {:>6} | {:>7} {:>7} {:>8} | {:>8} {:>8} | {:>5} | {:>7} {:>9} | {:>5}",
        "robot",
        "poses",
        "scans",
        "odom",
        "status",
        "pose/s",
        "scan/s",
        "kB/s",
        "lat p50",
        "lat p99",
        "lost",
        "dropped",
        "malformed",
        "mode"
    );
    for o in outcomes {
        let seen = observed.robots.get(&o.robot).cloned().unwrap_or_default();
        let mut lat = seen.latencies_ns.clone();
        let ms = |v: Option<u64>| {
            v.map_or_else(|| "-".to_owned(), |ns| format!("{:.2} ms", ns as f64 / 1e6))
        };
        let p50 = ms(quantile(&mut lat, 0.5));
        let p99 = ms(quantile(&mut lat, 0.99));
        let snap = o.result.clone().unwrap_or_else(|| o.stats.snapshot());
        let mode = seen
            .last_status
            .as_ref()
            .map_or_else(|| "-".to_owned(), |s| format!("{:?}", s.mode));
        println!(
            "{:>5} | {:>6} {:>6} {:>6} {:>6} | {:>7.1} {:>7.1} {:>8.1} | {:>8} {:>8} | {:>5} | {:>7} {:>9} | {:>5}",
            o.robot,
            seen.poses,
            seen.scans,
            seen.odom,
            seen.status,
            seen.poses as f64 / elapsed_s,
            seen.scans as f64 / elapsed_s,
            seen.bytes as f64 / elapsed_s / 1e3,
            p50,
            p99,
            seen.seq_gaps,
            snap.dropped,
            snap.malformed,
            mode,
        );
    }
    println!();
    println!(
        "columns: what the observer received from each robot via the relay; lat = arrival - sender stamp"
    );
    println!(
        "(one host clock); lost = sequence gaps; dropped/malformed = the robot's own inbound counters."
    );
    for o in outcomes {
        let heard: Vec<String> = (1..=args.robots)
            .filter(|&r| r != o.robot)
            .map(|r| format!("robot {r}: {}", report.poses_heard(o.robot, r)))
            .collect();
        println!("robot {} heard poses from {}", o.robot, heard.join(", "));
    }
    for (id, t) in &observed.relay_telemetry {
        let (rx, tx): (u64, u64) = t
            .neighbours
            .iter()
            .fold((0, 0), |(a, b), n| (a + n.bytes_in, b + n.bytes_out));
        println!(
            "relay {id}: {} neighbours, {:.1} kB in, {:.1} kB out (Zenoh transport counters)",
            t.neighbours.len(),
            rx as f64 / 1e3,
            tx as f64 / 1e3
        );
    }
}
