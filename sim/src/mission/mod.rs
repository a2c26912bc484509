//! The main job: a simulated multi-robot search-and-rescue mission, in lockstep.
//!
//! A site (a shipped world by default), N robots with laser, sonar, odometry, gyro and a
//! camera, each running the agent's own sans-IO core (`meshslam_agent::node::RobotNode`:
//! local SLAM, exploration, objects of interest, the messages it publishes), a relay and
//! the console at home, and a simulated mesh whose links come from the radio model every
//! tick ([`net`]). Robot 1 carries relays and drops them where its predicted link to the
//! mesh fades ([`relays`]). A scenario script can cut links, partition, kill and restart
//! nodes, move the relay and add loss. At the end: ATE, coverage, KQ, objects found, mesh
//! traffic, relay drops, the planner's proposal and time spent in danger zones
//! ([`report`]; the console marks the site's danger zones at the start, [`marks`]),
//! optionally the same
//! mission without the mesh side by side ([`compare`]), written to a directory with
//! maps and trajectories.
//!
//! Lockstep means simulated time advances one fixed tick at a time and the run is as
//! fast as the CPU allows (or paced with `--speed`); the same arguments give the same
//! report bytes. `--realtime` runs the same engine paced by the wall clock with real
//! agents over real Zenoh sessions (sensor bus, mesh through the userspace forwarder):
//! see [`crate::realtime`].

pub mod compare;
pub mod engine;
pub mod markdown;
pub mod marks;
pub mod net;
pub mod relays;
pub mod report;
pub mod serve;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

use crate::radio::RadioConfig;
use crate::robot::DiffDriveParams;
use crate::scenario::Scenario;
use crate::sensors::{CameraParams, GyroParams, LaserParams, OdometryParams, SonarParams};
use crate::world::generate::{WorldKind, generate};
use crate::world::{Site, load_site};
use engine::{ConsoleTap, Engine, EngineConfig, node_names};
use net::NetOptions;
use relays::RelayOptions;
pub use report::MissionReport;

/// `meshslam-sim` with no subcommand (and `meshslam-sim mission`).
#[derive(Debug, Clone, clap::Args)]
pub struct MissionArgs {
    /// The site: `small`, `office` or `collapsed` (the shipped worlds, regenerated from
    /// their seeds), or a map_server YAML path (with an optional TOML sidecar of marks).
    #[arg(long, default_value = "small")]
    pub world: String,
    /// Number of robots (robot 1 carries a relay).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(1..=32))]
    pub robots: u16,
    /// Seed of everything random (sensor noise, radio fading, loss, SLAM).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated mission length in seconds.
    #[arg(long = "duration", value_name = "SECONDS", default_value_t = 150.0)]
    pub duration_s: f64,
    /// Pace the run at this many times real time (0 = as fast as possible).
    #[arg(long, default_value_t = 0.0)]
    pub speed: f64,
    /// Lockstep simulation (the default).
    #[arg(long)]
    pub lockstep: bool,
    /// Real time: the agents are real agents over real Zenoh sessions (sensor bus; mesh
    /// through the userspace impairment forwarder), paced by the wall clock.
    #[arg(long, conflicts_with_all = ["lockstep", "speed"])]
    pub realtime: bool,
    /// Real time: where the simulator's sensor bus listens.
    #[arg(long, default_value = "tcp/127.0.0.1:0")]
    pub bus_listen: String,
    /// Real time: the agents are separate processes (containers, robots' computers) that
    /// dial the bus at `--bus-listen` (`[drive] kind = "bus"`); the simulator starts none
    /// and only drives the world. The report then has ground truth only (no SLAM).
    #[arg(long, requires = "realtime")]
    pub external_agents: bool,
    /// Real time: how long every robot's agent gets to answer on the bus before the
    /// mission starts.
    #[arg(
        long = "bus-ready-timeout-s",
        value_name = "SECONDS",
        default_value_t = 60.0
    )]
    pub bus_ready_timeout_s: f64,
    /// Real time: the mission name (the key namespace of the bus and the mesh) the agents
    /// use, e.g. the `mission` of external agents' configs. Lockstep runs are `sim`.
    #[arg(long, default_value = engine::MISSION, requires = "realtime")]
    pub mission: String,
    /// Scenario script (TOML, docs/radio.md) with node names robot-N, relay-1, console-0.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Write report.json, timing.json, trajectories and maps here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Simulation tick in milliseconds.
    #[arg(long = "tick-ms", default_value_t = 50)]
    pub tick_ms: u64,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Relays robot 1 carries and drops where its predicted link to the mesh fades.
    #[arg(long = "carry-relays", value_name = "N", default_value_t = 2)]
    pub carry_relays: u32,
    /// Standing relays (`relay-1`..), at the site's docks in turn (home when it has none).
    #[arg(long = "standing-relays", value_name = "N", default_value_t = 1)]
    pub standing_relays: usize,
    /// Real time: write the radio model's link table here (JSON, replaced atomically
    /// twice a second) for `meshslam-sim impair-follow` to apply to the mesh's interfaces.
    #[arg(long = "links-out", value_name = "FILE", requires = "realtime")]
    pub links_out: Option<PathBuf>,
    /// Also run the same mission with every mesh link cut (the robots map alone) and
    /// report both side by side.
    #[arg(long)]
    pub compare_no_mesh: bool,
    /// Robots follow the master's frontier assignment (the agents'
    /// `autonomy.master_assignment = true`; off by default, see docs/benchmarks.md).
    #[arg(long)]
    pub master_assignment: bool,
    /// The console does not mark the site's danger zones (the robots do not know them).
    #[arg(long)]
    pub no_danger_marks: bool,
    /// How much the console grows each danger-zone disc for the offset between the
    /// robots' local frames and home (default: the farthest a robot starts from home).
    #[arg(long = "danger-margin-m", value_name = "METRES")]
    pub danger_margin_m: Option<f64>,
    /// Serve the operator's console (web UI, view only) here while a lockstep mission
    /// runs, fed what reaches the simulated console node; `off` to not serve it. A busy
    /// port only warns.
    #[arg(long, value_name = "ADDR|off", default_value = DEFAULT_CONSOLE)]
    pub console: String,
}

/// Where the main job serves its console.
pub const DEFAULT_CONSOLE: &str = "127.0.0.1:8080";

impl Default for MissionArgs {
    fn default() -> Self {
        Self {
            world: "small".into(),
            robots: 3,
            seed: 1,
            duration_s: 150.0,
            speed: 0.0,
            lockstep: true,
            realtime: false,
            bus_listen: "tcp/127.0.0.1:0".into(),
            external_agents: false,
            bus_ready_timeout_s: 60.0,
            mission: engine::MISSION.into(),
            scenario: None,
            out: None,
            tick_ms: 50,
            quiet: false,
            carry_relays: 2,
            standing_relays: 1,
            links_out: None,
            compare_no_mesh: false,
            master_assignment: false,
            no_danger_marks: false,
            danger_margin_m: None,
            console: DEFAULT_CONSOLE.into(),
        }
    }
}

/// Host-dependent figures, kept out of the reproducible report.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Timing {
    pub wall_s: f64,
    pub sim_s: f64,
    /// Simulated seconds per wall-clock second.
    pub real_time_factor: f64,
    pub ticks: u64,
}

/// A finished mission: the report and what it took.
#[derive(Debug)]
pub struct Outcome {
    pub report: MissionReport,
    pub timing: Timing,
    pub engine: Engine,
}

/// A shipped world by name, or a map_server YAML path.
pub fn load_world(spec: &str) -> anyhow::Result<Site> {
    let kind = match spec {
        "small" => Some((WorldKind::Small, 1)),
        "office" => Some((WorldKind::Office, 2)),
        "collapsed" => Some((WorldKind::Collapsed, 3)),
        _ => None,
    };
    match kind {
        Some((k, seed)) => generate(k, seed, spec).with_context(|| format!("generate {spec}")),
        None => load_site(std::path::Path::new(spec)).with_context(|| format!("load {spec}")),
    }
}

/// The engine configuration for `args` (the mission's sensor and robot models).
pub fn engine_config(args: &MissionArgs) -> anyhow::Result<EngineConfig> {
    anyhow::ensure!(
        args.duration_s.is_finite() && args.duration_s > 0.0,
        "--duration must be > 0"
    );
    anyhow::ensure!(
        (1..=1000).contains(&args.tick_ms),
        "--tick-ms must be 1..=1000"
    );
    let tick_ns = args.tick_ms * 1_000_000;
    let every = |hz: f64| {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let n = (1e9 / hz / tick_ns as f64).round() as u64;
        n.max(1)
    };
    anyhow::ensure!(args.carry_relays <= 64, "--carry-relays must be 0..=64");
    anyhow::ensure!(
        args.standing_relays <= 16,
        "--standing-relays must be 0..=16"
    );
    anyhow::ensure!(
        args.danger_margin_m
            .is_none_or(|m| m.is_finite() && (0.0..=100.0).contains(&m)),
        "--danger-margin-m must be 0..=100"
    );
    let names = node_names(
        args.robots,
        args.standing_relays + args.carry_relays as usize,
    );
    let scenario = args
        .scenario
        .as_deref()
        .map(|p| Scenario::load(p, &names).with_context(|| format!("scenario {}", p.display())))
        .transpose()?;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let duration_ns = (args.duration_s * 1e9) as u64;
    Ok(EngineConfig {
        robots: args.robots,
        seed: args.seed,
        duration_ns,
        tick_ns,
        laser_every: every(10.0),
        sonar_every: every(5.0),
        camera_every: every(2.0),
        laser: LaserParams {
            range_max_m: 10.0,
            ..LaserParams::default()
        },
        sonar: Some(SonarParams::default()),
        camera: CameraParams::default(),
        drive: DiffDriveParams::default(),
        odometry: OdometryParams::default(),
        gyro: GyroParams::default(),
        radio: RadioConfig::default(),
        net: NetOptions::default(),
        slam: meshslam_slam::options::SlamOptions::default(),
        scenario,
        relays: RelayOptions {
            carried: args.carry_relays,
            standing: args.standing_relays,
            ..RelayOptions::default()
        },
        master_assignment: args.master_assignment,
        danger_marks: !args.no_danger_marks,
        danger_margin_m: args.danger_margin_m,
    })
}

/// Runs the mission and returns its report, printing nothing but the progress bar. With
/// `--compare-no-mesh` the same mission runs again with the mesh disabled first, and the
/// report holds both side by side (the timing is the mission's own).
pub fn simulate(args: &MissionArgs) -> anyhow::Result<Outcome> {
    simulate_with(args, None)
}

/// [`simulate`], the mission's console messages also going to `tap` (lockstep only).
pub fn simulate_with(args: &MissionArgs, tap: Option<ConsoleTap>) -> anyhow::Result<Outcome> {
    if args.realtime {
        return crate::realtime::run_blocking(args);
    }
    let config = engine_config(args)?;
    let site = load_world(&args.world)?;
    let scenario_name = config.scenario.as_ref().map(|s| s.name.clone());
    let alone = if args.compare_no_mesh {
        let mut c = config.clone();
        c.net.mesh_disabled = true;
        let mut engine = Engine::new(c, site.clone())?;
        run_engine(&mut engine, args, "no-mesh")?;
        Some(report::build(&engine, scenario_name.clone())?.0)
    } else {
        None
    };
    let mut engine = Engine::new(config, site)?;
    engine.console_tap = tap;
    let wall_s = run_engine(&mut engine, args, "mission")?;
    engine.console_tap = None;
    let (mut report, artifacts) = report::build(&engine, scenario_name)?;
    if let Some(alone) = &alone {
        report.compare_no_mesh = Some(compare::side_by_side(&report, alone));
    }
    finish(engine, report, &artifacts, wall_s, args)
}

/// The end of a mission run, lockstep or real time: its timing, the `--out` files, the
/// outcome.
pub(crate) fn finish(
    engine: Engine,
    report: report::MissionReport,
    artifacts: &report::Artifacts,
    wall_s: f64,
    args: &MissionArgs,
) -> anyhow::Result<Outcome> {
    let sim_s = engine.now_ns() as f64 * 1e-9;
    let timing = Timing {
        wall_s,
        sim_s,
        real_time_factor: if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        ticks: engine.tick,
    };
    if let Some(dir) = &args.out {
        report::write(dir, &engine, &report, artifacts, &timing)?;
    }
    Ok(Outcome {
        report,
        timing,
        engine,
    })
}

/// Steps `engine` to the end (paced by `--speed`) behind a progress bar; the wall time.
fn run_engine(engine: &mut Engine, args: &MissionArgs, label: &str) -> anyhow::Result<f64> {
    let total = engine.total_ticks() + 1;
    let bar = if args.quiet {
        ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden())
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {label} [{{bar:30}}] {{pos}}/{{len}} ticks {{msg}} ({{eta}})"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let started = Instant::now();
    while !engine.finished() {
        engine.step()?;
        if engine.tick.is_multiple_of(20) {
            bar.set_position(engine.tick);
            bar.set_message(format!("t = {:.0} s", engine.now_ns() as f64 * 1e-9));
        }
        if args.speed > 0.0 {
            let target = Duration::from_secs_f64(engine.now_ns() as f64 * 1e-9 / args.speed);
            if let Some(wait) = target.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
    }
    bar.finish_and_clear();
    Ok(started.elapsed().as_secs_f64())
}

/// Runs the mission and prints the summary.
pub fn run(args: &MissionArgs) -> anyhow::Result<()> {
    let served = if args.realtime || args.console == "off" {
        None
    } else {
        match serve::serve(
            &args.console,
            format!("simulated mission, seed {}", args.seed),
        ) {
            Ok(c) => {
                eprintln!(
                    "console: {} (view only, while the mission runs; --console off to skip)",
                    c.url()
                );
                Some(c)
            }
            Err(err) => {
                tracing::warn!("the console is not served: {err:#}");
                None
            }
        }
    };
    let outcome = simulate_with(args, served.as_ref().map(serve::ServedConsole::tap));
    if let Some(c) = served
        && let Err(err) = c.stop()
    {
        tracing::warn!("{err:#}");
    }
    let outcome = outcome?;
    print_summary(&outcome.report, &outcome.timing);
    if let Some(dir) = &args.out {
        println!("written to {}", dir.display());
    }
    Ok(())
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "—".into(), |v| format!("{v:.3}{unit}"))
}

/// The stdout summary.
pub fn print_summary(r: &MissionReport, t: &Timing) {
    println!(
        "mission on '{}': {} robots, seed {}, {:.0} s simulated in {:.1} s (x{:.1} real time){}",
        r.world,
        r.robots,
        r.seed,
        t.sim_s,
        t.wall_s,
        t.real_time_factor,
        r.scenario
            .as_ref()
            .map_or_else(String::new, |s| format!(", scenario '{s}'"))
    );
    println!(
        "coverage {:.1} % of {:.0} m² reachable ({:.0} m² seen), KQ {} m²/m",
        100.0 * r.coverage,
        r.reachable_m2,
        r.seen_m2,
        opt(r.kq_m2_per_m, "")
    );
    println!(
        "{:<9} {:>8} {:>6} {:>9} {:>8} {:>12} {:>12} {:>6}  autonomy",
        "robot", "driven m", "scans", "coll. w/r", "cover %", "ATE local m", "ATE glob. m", "OOIs"
    );
    for p in &r.per_robot {
        println!(
            "{:<9} {:>8.1} {:>6} {:>9} {:>8.1} {:>12} {:>12} {:>6}  {}{}",
            p.name,
            p.driven_m,
            p.scans,
            format!("{}/{}", p.collisions, p.robot_collisions),
            100.0 * p.coverage,
            opt(p.ate_local.map(|a| a.start_aligned.rmse_m), ""),
            opt(p.ate_global.map(|a| a.best_fit.rmse_m), ""),
            p.objects_located,
            p.autonomy,
            if p.restarts > 0 {
                format!(" (restarted {}x)", p.restarts)
            } else {
                String::new()
            }
        );
    }
    match &r.global_common_fit {
        Some(f) => println!(
            "global frame, one fit for all robots: worst end error {:.3} m; ATE {}",
            f.worst_end_error_m,
            f.robots
                .iter()
                .map(|p| format!("{} {:.3} m", p.name, p.ate.rmse_m))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => println!("global frame: no robot placed in the global map yet"),
    }
    let o = &r.objects;
    println!(
        "objects of interest: {} true, {} seen by a camera, {} reported to the console → {} after de-duplication; precision {}, recall {:.2}, mean error {}",
        o.truth,
        o.seen_by_camera,
        o.reported,
        o.tracks.len(),
        opt(o.precision, ""),
        o.recall,
        opt(o.mean_error_m, " m")
    );
    println!(
        "{:<8} {:>10} {:>12} {:>10} {:>12} {:>9} {:>7} {:>9}",
        "traffic",
        "published",
        "pub. bytes",
        "delivered",
        "deliv. bytes",
        "unreach.",
        "lost",
        "overflow"
    );
    for (class, s) in &r.traffic {
        println!(
            "{:<8} {:>10} {:>12} {:>10} {:>12} {:>9} {:>7} {:>9}",
            class,
            s.published,
            s.published_bytes,
            s.delivered,
            s.delivered_bytes,
            s.unreachable,
            s.lost,
            s.overflow
        );
    }
    let d = &r.danger;
    println!(
        "danger zones: {} on the site, {} disc mark(s) from the console; time inside {}; entries {}",
        d.zones,
        d.marks,
        r.per_robot
            .iter()
            .map(|p| format!("{} {:.1} s", p.name, p.danger_inside_s))
            .collect::<Vec<_>>()
            .join(", "),
        d.entries
    );
    println!(
        "mesh: {} partition change(s); last: {:?}",
        r.partitions.len().saturating_sub(1),
        r.partitions.last().map(|p| &p.groups)
    );
    if let Some(rt) = &r.realtime {
        let l = &rt.tick_lag;
        println!(
            "real time: tick lag max {:.1} ms, mean {:.2} ms, {} of {} ticks more than a tick late; bus {} frames out, {} motion requests in ({} malformed); forwarder carried {} bytes",
            l.max_ms,
            l.mean_ms,
            l.late_ticks,
            l.ticks,
            rt.bus.frames_sent,
            rt.bus.motion_received,
            rt.bus.motion_malformed,
            rt.mesh_bytes_forwarded
        );
    }
    print_relays(&r.relays);
    if let Some(c) = &r.compare_no_mesh {
        println!(
            "{:<28} {:>10} {:>10}",
            "with / without the mesh", "mesh", "no mesh"
        );
        let (a, b) = (&c.mesh, &c.no_mesh);
        println!(
            "{:<28} {:>10.1} {:>10.1}",
            "coverage %",
            100.0 * a.coverage,
            100.0 * b.coverage
        );
        println!(
            "{:<28} {:>10} {:>10}",
            "KQ m²/m",
            opt(a.kq_m2_per_m, ""),
            opt(b.kq_m2_per_m, "")
        );
        println!(
            "{:<28} {:>10} {:>10}",
            "objects found (console)", a.objects_found, b.objects_found
        );
        println!(
            "{:<28} {:>10} {:>10}",
            "messages delivered", a.delivered_messages, b.delivered_messages
        );
        for (p, q) in a.per_robot.iter().zip(&b.per_robot) {
            println!(
                "{:<28} {:>10} {:>10}",
                format!("{} ATE local m", p.name),
                opt(p.ate_local_m, ""),
                opt(q.ate_local_m, "")
            );
        }
    }
}

fn print_relays(r: &relays::RelaysReport) {
    let drops: Vec<String> = r
        .drops
        .iter()
        .map(|d| {
            format!(
                "{} at ({:.1}, {:.1}) t = {:.1} s",
                d.name, d.position_m[0], d.position_m[1], d.at_s
            )
        })
        .collect();
    println!(
        "relays: {} dropped {} of {}{}{}",
        r.carrier.as_deref().unwrap_or("no robot"),
        r.drops.len(),
        r.carried,
        if drops.is_empty() { "" } else { ": " },
        drops.join(", ")
    );
    if let Some(p) = &r.plan {
        let proposed: Vec<String> = p
            .proposed_m
            .iter()
            .map(|q| format!("({:.1}, {:.1})", q[0], q[1]))
            .collect();
        println!(
            "relay plan: proposed {}; explored area linked to the console: {:.1} % standing, {:.1} % with the drops, {:.1} % with the proposal",
            if proposed.is_empty() {
                "nothing".to_owned()
            } else {
                proposed.join(", ")
            },
            100.0 * p.covered_standing,
            100.0 * p.covered_with_drops,
            100.0 * p.covered_with_proposed
        );
    }
}
