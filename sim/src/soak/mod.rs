//! `meshslam-sim soak`: issue 8's soak and load run on the lockstep mission engine.
//!
//! N robots (the agent's own core each) and R fixed relays explore a site for a long
//! simulated time, faster than real time, while the console sends a steady stream of
//! commands ([`teleop`]). Every simulated minute the process's resident memory is sampled
//! ([`rss`]); at the end every finished sub-map is checked against who holds it
//! ([`audit`]). Each robot has its on-disk sub-map store as the agent does ([`stores`]):
//! held sub-maps leave memory once stored, a bounded cache of them kept, and are read back
//! when a peer or the merge needs them (`--no-store`: everything in memory). A panic
//! anywhere ends the run (and fails the command).
//!
//! Wall time and memory are host figures (docs/benchmarks.md); the invariants (no command
//! lost once the mesh scheduled it, no sub-map lost, none held twice) are what the CI
//! test checks.

pub mod audit;
pub mod rss;
pub mod stores;
pub mod teleop;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use meshslam_wire::MissionId;
use serde::Serialize;

use crate::mission::engine::{Engine, MISSION};
use crate::mission::{MissionArgs, engine_config, load_world};
use audit::{Audit, SubmapTally};
use meshslam_agent::config::DEFAULT_STORE_CACHE_KIB;
use stores::{StoreTally, Stores};
use teleop::{DELIVERY_DEADLINE_NS, Operator, TeleopTally};

/// `meshslam-sim soak`.
#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    /// The site (as for `mission`); `office` has two docks for the two relays.
    #[arg(long, default_value = "office")]
    pub world: String,
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u16).range(1..=32))]
    pub robots: u16,
    /// Fixed relays, at the site's docks in turn.
    #[arg(long, default_value_t = 2)]
    pub relays: usize,
    /// Simulated seconds.
    #[arg(long = "duration", value_name = "SECONDS", default_value_t = 1800.0)]
    pub duration_s: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long = "tick-ms", default_value_t = 50)]
    pub tick_ms: u64,
    /// Console commands per second (teleop twists and resumes, robots in turn).
    #[arg(long = "command-hz", default_value_t = 2.0)]
    pub command_hz: f64,
    /// Memory sample period, simulated seconds.
    #[arg(long = "sample-s", default_value_t = 60.0)]
    pub sample_s: f64,
    /// Sub-maps finished this long before the end must have reached every robot that
    /// was reachable from their producer for as long.
    #[arg(long = "settle-s", default_value_t = 60.0)]
    pub settle_s: f64,
    /// Write soak.json here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Keep every held sub-map in memory, no store (as before the stores).
    #[arg(long)]
    pub no_store: bool,
    /// The robots' stores go under this folder (`robot-<id>/`, must be empty); default a
    /// temporary folder, removed at the end.
    #[arg(long, value_name = "DIR")]
    pub store_dir: Option<PathBuf>,
    /// Most KiB of held sub-maps' bodies each robot keeps in memory (the agent's
    /// `store_cache_kib`).
    #[arg(long = "cache-kib", default_value_t = DEFAULT_STORE_CACHE_KIB)]
    pub cache_kib: u64,
}

impl Default for SoakArgs {
    fn default() -> Self {
        Self {
            world: "office".into(),
            robots: 16,
            relays: 2,
            duration_s: 1800.0,
            seed: 1,
            tick_ms: 50,
            command_hz: 2.0,
            sample_s: 60.0,
            settle_s: 60.0,
            out: None,
            no_store: false,
            store_dir: None,
            cache_kib: DEFAULT_STORE_CACHE_KIB,
        }
    }
}

/// One memory sample.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RssSample {
    pub sim_s: f64,
    pub wall_s: f64,
    pub rss_mib: f64,
    /// Sub-map copies held over all robots at that moment.
    pub submap_copies: u64,
    /// What the robots hold, by part, summed over all robots (sizes, not the allocator).
    pub parts: MemoryParts,
    /// The robots holding a merger (master of their part of the mesh) at that moment.
    pub mergers: Vec<MergerHolder>,
    /// The mesh's connected parts then (node names; robots, relays, console).
    pub mesh_parts: Vec<Vec<String>>,
}

/// A robot holding a merger, and what its merge holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MergerHolder {
    pub robot: u16,
    /// Sub-maps fed into its merge.
    pub submaps: usize,
    pub grids_mib: f64,
    pub matchers_mib: f64,
}

#[allow(clippy::cast_precision_loss)]
fn mergers(engine: &Engine) -> Vec<MergerHolder> {
    let b = |x: u64| x as f64 / (1024.0 * 1024.0);
    engine
        .robots
        .iter()
        .filter_map(|r| r.node.as_ref())
        .filter_map(|n| {
            let s = n.global_map().merger()?.stats();
            Some(MergerHolder {
                robot: n.robot().0,
                submaps: s.submaps,
                grids_mib: b(s.grid_bytes as u64),
                matchers_mib: b(s.matcher_bytes as u64),
            })
        })
        .collect()
}

fn mesh_parts(engine: &Engine) -> Vec<Vec<String>> {
    engine
        .net
        .partitions()
        .last()
        .map(|(_, g)| g.clone())
        .unwrap_or_default()
}

/// Heap bytes by owner, summed over all robots, MiB (estimates from data sizes).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct MemoryParts {
    /// Local SLAM's finished sub-maps: their frozen grids.
    pub slam_finished_grids_mib: f64,
    /// Local SLAM's loop-closure matchers (precomputed max grids).
    pub slam_matchers_mib: f64,
    /// The particles' active sub-maps (distinct tiles).
    pub slam_active_mib: f64,
    /// Trajectory records and the pose graph.
    pub slam_trajectory_mib: f64,
    /// Replication's held wire sub-maps: their compressed chunks in memory (a bounded
    /// cache with a store) and their index entries.
    pub replication_mib: f64,
    /// The master's merge: sub-map grids (frozen, rebuilt from the wire form).
    pub merge_grids_mib: f64,
    /// The master's merge: prepared matchers.
    pub merge_matchers_mib: f64,
}

impl MemoryParts {
    #[must_use]
    pub fn total_mib(&self) -> f64 {
        self.slam_finished_grids_mib
            + self.slam_matchers_mib
            + self.slam_active_mib
            + self.slam_trajectory_mib
            + self.replication_mib
            + self.merge_grids_mib
            + self.merge_matchers_mib
    }
}

#[allow(clippy::cast_precision_loss)]
fn parts(engine: &Engine) -> MemoryParts {
    let b = |x: u64| x as f64 / (1024.0 * 1024.0);
    let mut p = MemoryParts::default();
    for n in engine.robots.iter().filter_map(|r| r.node.as_ref()) {
        let m = n.mapping().slam().memory();
        p.slam_finished_grids_mib += b(m.finished_grid_bytes);
        p.slam_matchers_mib += b(m.matcher_bytes);
        p.slam_active_mib += b(m.active_grid_bytes);
        p.slam_trajectory_mib += b(m.trajectory_bytes);
        p.replication_mib += b(n.replication().held_bytes());
        if let Some(merger) = n.global_map().merger() {
            let s = merger.stats();
            p.merge_grids_mib += b(s.grid_bytes as u64);
            p.merge_matchers_mib += b(s.matcher_bytes as u64);
        }
    }
    p
}

/// What the run measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoakReport {
    pub world: String,
    pub robots: u16,
    pub relays: usize,
    pub seed: u64,
    pub sim_s: f64,
    pub wall_s: f64,
    pub rss: Vec<RssSample>,
    pub peak_rss_mib: f64,
    pub teleop: TeleopTally,
    pub submaps: SubmapTally,
    /// Sub-map traffic the mesh carried (chunks, requests, indexes), bytes delivered.
    pub submap_bytes_delivered: u64,
    /// The robots' stores (none with `--no-store`).
    pub store: Option<StoreTally>,
    /// Loop-closure matchers built over all robots (a sub-map's again after the matcher
    /// cache bound dropped it: what the bound costs in CPU).
    pub matchers_built: u64,
    /// Own finished grids local SLAM evicted to the store, read back from it (for loop
    /// closure, and for the map render, which does not keep them), and reads that failed,
    /// over all robots.
    pub own_grids_evicted: u64,
    pub own_grids_loaded: u64,
    pub own_grid_load_failures: u64,
}

#[allow(clippy::cast_precision_loss)]
fn mib(kib: u64) -> f64 {
    kib as f64 / 1024.0
}

fn copies(engine: &Engine) -> u64 {
    engine
        .robots
        .iter()
        .filter_map(|r| r.node.as_ref())
        .map(|n| n.replication().len() as u64)
        .sum()
}

fn slam_sum(engine: &Engine, f: impl Fn(&meshslam_slam::slam::SlamStats) -> u64) -> u64 {
    engine
        .robots
        .iter()
        .filter_map(|r| r.node.as_ref())
        .map(|n| f(&n.mapping().slam().stats()))
        .sum()
}

/// Runs the soak and returns its figures.
pub fn simulate(args: &SoakArgs) -> anyhow::Result<SoakReport> {
    anyhow::ensure!(args.relays >= 1, "--relays must be at least 1");
    anyhow::ensure!(
        args.sample_s > 0.0 && args.command_hz > 0.0 && args.settle_s >= 0.0,
        "--sample-s and --command-hz must be > 0, --settle-s >= 0"
    );
    let mission_args = MissionArgs {
        world: args.world.clone(),
        robots: args.robots,
        seed: args.seed,
        duration_s: args.duration_s,
        tick_ms: args.tick_ms,
        quiet: true,
        ..MissionArgs::default()
    };
    let config = engine_config(&mission_args)?;
    let site = load_world(&args.world)?;
    let mut engine = Engine::with_relays(config, site, args.relays)?;
    let mut stores = if args.no_store {
        None
    } else {
        let cache_bytes = args.cache_kib.saturating_mul(1024);
        Some(Stores::open(
            args.store_dir.as_deref(),
            cache_bytes,
            &mut engine,
        )?)
    };
    let mission = MissionId::new(MISSION).context("mission id")?;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let to_ns = |s: f64| (s * 1e9) as u64;
    let end_ns = engine.total_ticks() * engine.config.tick_ns;
    // Commands from 5 s in (robots up) until they can still arrive before the end.
    let mut operator = Operator::new(mission, args.command_hz, 5_000_000_000);
    let stop_commands_ns = end_ns.saturating_sub(2 * DELIVERY_DEADLINE_NS);
    let mut audit = Audit::default();
    let sample_ns = to_ns(args.sample_s).max(1);
    let mut next_sample_ns = 0;
    let mut rss = Vec::new();
    let started = Instant::now();
    while !engine.finished() {
        let now_ns = engine.now_ns();
        if now_ns >= next_sample_ns {
            next_sample_ns += sample_ns;
            if let Some((now_kib, _)) = rss::rss_kib() {
                rss.push(RssSample {
                    sim_s: now_ns as f64 * 1e-9,
                    wall_s: started.elapsed().as_secs_f64(),
                    rss_mib: mib(now_kib),
                    submap_copies: copies(&engine),
                    parts: parts(&engine),
                    mergers: mergers(&engine),
                    mesh_parts: mesh_parts(&engine),
                });
            }
        }
        operator.before_tick(&mut engine, now_ns, stop_commands_ns);
        engine.step()?;
        if let Some(s) = stores.as_mut() {
            s.persist(&mut engine);
        }
        operator.after_tick(&engine, now_ns);
        audit.after_tick(&engine, now_ns);
    }
    let wall_s = started.elapsed().as_secs_f64();
    let now_ns = engine.now_ns();
    if let Some((now_kib, _)) = rss::rss_kib() {
        rss.push(RssSample {
            sim_s: now_ns as f64 * 1e-9,
            wall_s,
            rss_mib: mib(now_kib),
            submap_copies: copies(&engine),
            parts: parts(&engine),
            mergers: mergers(&engine),
            mesh_parts: mesh_parts(&engine),
        });
    }
    let peak_rss_mib = rss::rss_kib().map_or(0.0, |(_, peak)| mib(peak));
    Ok(SoakReport {
        world: args.world.clone(),
        robots: args.robots,
        relays: args.relays,
        seed: args.seed,
        sim_s: now_ns as f64 * 1e-9,
        wall_s,
        rss,
        peak_rss_mib,
        teleop: operator.finish(&engine),
        submaps: audit.finish(&engine, end_ns, to_ns(args.settle_s)),
        submap_bytes_delivered: engine
            .net
            .stats()
            .get("submap")
            .map_or(0, |s| s.delivered_bytes),
        store: stores.map(|s| s.verify(&engine)),
        matchers_built: engine
            .robots
            .iter()
            .filter_map(|r| r.node.as_ref())
            .map(|n| n.mapping().slam().stats().matchers_built)
            .sum(),
        own_grids_evicted: slam_sum(&engine, |s| s.grids_evicted),
        own_grids_loaded: slam_sum(&engine, |s| s.grids_loaded),
        own_grid_load_failures: slam_sum(&engine, |s| s.grid_load_failures),
    })
}

/// Runs the soak, prints the figures, writes soak.json when asked.
pub fn run(args: &SoakArgs) -> anyhow::Result<()> {
    let r = simulate(args)?;
    print_summary(&r);
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
        let path = dir.join("soak.json");
        let json = serde_json::to_string_pretty(&r).context("soak report as JSON")?;
        std::fs::write(&path, json).with_context(|| format!("write {}", path.display()))?;
        println!("written to {}", path.display());
    }
    let unreadable = r.store.as_ref().map_or(0, |s| s.unreadable);
    anyhow::ensure!(
        unreadable == 0,
        "soak invariants broken: {unreadable} held sub-maps cannot be read back"
    );
    anyhow::ensure!(
        r.own_grid_load_failures == 0,
        "soak invariants broken: {} own finished grids could not be read back",
        r.own_grid_load_failures
    );
    anyhow::ensure!(
        r.teleop.lost == 0 && r.submaps.lost == 0 && r.submaps.conflicts == 0,
        "soak invariants broken: {} commands lost, {} sub-maps lost, {} conflicts",
        r.teleop.lost,
        r.submaps.lost,
        r.submaps.conflicts
    );
    Ok(())
}

/// The stdout summary.
pub fn print_summary(r: &SoakReport) {
    println!(
        "soak on '{}': {} robots, {} relays, seed {}: {:.0} s simulated in {:.1} s wall (x{:.1} real time)",
        r.world,
        r.robots,
        r.relays,
        r.seed,
        r.sim_s,
        r.wall_s,
        if r.wall_s > 0.0 {
            r.sim_s / r.wall_s
        } else {
            0.0
        }
    );
    println!(
        "{:>7} {:>7} {:>8} {:>7} | {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
        "sim s",
        "wall s",
        "RSS MiB",
        "copies",
        "fin.grd",
        "lc.mat",
        "active",
        "traj",
        "repl",
        "mrg.grd",
        "mrg.mat",
        "sum"
    );
    for s in &r.rss {
        let p = &s.parts;
        println!(
            "{:>7.0} {:>7.1} {:>8.1} {:>7} | {:>7.1} {:>7.1} {:>7.1} {:>7.1} {:>7.1} {:>7.1} {:>7.1} {:>7.1}",
            s.sim_s,
            s.wall_s,
            s.rss_mib,
            s.submap_copies,
            p.slam_finished_grids_mib,
            p.slam_matchers_mib,
            p.slam_active_mib,
            p.slam_trajectory_mib,
            p.replication_mib,
            p.merge_grids_mib,
            p.merge_matchers_mib,
            p.total_mib()
        );
    }
    for s in &r.rss {
        let holders: Vec<String> = s
            .mergers
            .iter()
            .map(|m| {
                format!(
                    "robot-{} ({} sub-maps, {:.1} + {:.1} MiB)",
                    m.robot, m.submaps, m.grids_mib, m.matchers_mib
                )
            })
            .collect();
        println!(
            "{:>7.0} s: merger held by {}; mesh in {} part(s){}",
            s.sim_s,
            if holders.is_empty() {
                "none".to_owned()
            } else {
                holders.join(", ")
            },
            s.mesh_parts.len(),
            if s.mesh_parts.len() > 1 {
                format!(": {:?}", s.mesh_parts)
            } else {
                String::new()
            }
        );
    }
    println!(
        "peak RSS {:.1} MiB; {} loop-closure matchers built; own finished grids: {} evicted, {} read back, {} unreadable",
        r.peak_rss_mib,
        r.matchers_built,
        r.own_grids_evicted,
        r.own_grids_loaded,
        r.own_grid_load_failures
    );
    let t = &r.teleop;
    println!(
        "commands: {} sent ({} teleop), {} scheduled by the mesh, {} taken by the robots ({} refused), {} lost; radio loss {}, unreachable {}, skipped {}; latency mean {:.1} ms, max {:.1} ms",
        t.sent,
        t.sent_teleop,
        t.scheduled,
        t.delivered,
        t.rejected,
        t.lost,
        t.radio_lost,
        t.unreachable,
        t.skipped_unreachable,
        t.mean_latency_ms,
        t.max_latency_ms
    );
    let s = &r.submaps;
    println!(
        "sub-maps: {} finished ({} settled), {} held by all robots, {} by the master ({:?}); {} owed copies, {} lost, {} conflicts; {} MB of sub-map traffic delivered",
        s.finished,
        s.settled,
        s.held_by_all,
        s.held_by_master,
        s.master,
        s.owed,
        s.lost,
        s.conflicts,
        r.submap_bytes_delivered / 1_000_000
    );
    for l in &s.lost_listed {
        println!("  lost: {l}");
    }
    match &r.store {
        Some(st) => println!(
            "stores: cache {} KiB per robot; {} entries written ({:.1} MiB), {} failed; {} bodies evicted, {} read back for peers, {} lost to damage; {} held sub-maps read back at the end, {} unreadable",
            st.cache_bytes / 1024,
            st.stored,
            st.stored_bytes as f64 / (1024.0 * 1024.0),
            st.write_failures,
            st.evicted,
            st.reloaded,
            st.archive_lost,
            st.verified,
            st.unreadable
        ),
        None => println!("stores: none (--no-store: every held sub-map in memory)"),
    }
}
