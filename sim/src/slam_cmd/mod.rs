//! `meshslam-sim slam INPUT [--relations FILE] [--out DIR]`: replays a log through the SLAM
//! engine (or the odometry-only baseline), scores it with the relation metric and writes
//! trajectory, map and metrics.

mod engine;
mod odometry;
pub mod process_stats;
pub mod seeds;
mod summary;

pub use engine::raster_of;
pub use odometry::interpolate as interpolate_odometry;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use meshslam_slam::{OdometryInput, Pose2};

use crate::dataset::{self, EventOrder, LogMeta, ReadOptions, SensorEvent, SensorLog};
use crate::metrics::relations::{self, RelationReport, Stamped};
use crate::output;

/// Arguments of the `slam` subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct SlamArgs {
    /// The log: a ROS 1 bag (.bag) or a CARMEN log (plain or .gz).
    pub input: PathBuf,
    /// Ground-truth relations (Kümmerle et al. 2009 format) to score the trajectory.
    #[arg(long)]
    pub relations: Option<PathBuf>,
    /// Output folder (default: out/<input file stem>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Baseline: the trajectory is the raw odometry interpolated at each scan stamp.
    #[arg(long)]
    pub odometry_only: bool,
    /// Skip malformed records (counted and reported) instead of failing on the first.
    #[arg(long)]
    pub skip_malformed: bool,
    /// Start at scan N + 1: the first N scans and the events before the next are dropped
    /// (a robot switched on mid-log). Applied before `--max-scans`.
    #[arg(long, default_value_t = 0)]
    pub skip_scans: usize,
    /// Only the first N scans of the log (and the events before them).
    #[arg(long)]
    pub max_scans: Option<usize>,
    /// Largest gap between a relation stamp and a trajectory stamp that still matches, ms.
    #[arg(long, default_value_t = 10.0)]
    pub match_tolerance_ms: f64,
    /// Event order for logs whose stamps run backwards in record order.
    #[arg(long, value_enum, default_value_t = EventOrder::Stamp)]
    pub order: EventOrder,
    /// Engine parameters (TOML, the format of crates/slam/config/default.toml); default:
    /// the shipped defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed of the engine's random numbers (same seed, same log: same result).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Robustness benchmark: run the log once per seed (`A..B`, end excluded, or a comma
    /// list `0,3,7`), each into `OUT/seed-N/`, and write `OUT/seeds.json` with the
    /// per-seed errors, their mean, median and worst, and how many seeds failed.
    #[arg(long, conflicts_with = "seed", value_parser = seeds::parse_seed_list)]
    pub seeds: Option<seeds::SeedList>,
    /// With `--seeds`: a run whose mean translational relation error is above this (m)
    /// counts as failed (GMapping's published intel figure is 0.070 m).
    #[arg(long, default_value_t = 0.1, requires = "seeds")]
    pub fail_above_m: f64,
}

/// What one run produced, also written as `metrics.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SlamRunReport {
    pub input: PathBuf,
    pub engine: String,
    pub scans: usize,
    pub relations_file: Option<PathBuf>,
    pub relations: Option<RelationReport>,
    /// Whole command, reading included (with `--seeds`: this seed's run only; the log is
    /// read once, before the first seed, and `read_wall_s` is that read).
    pub runtime_wall_s: f64,
    pub read_wall_s: f64,
    pub engine_wall_s: f64,
    pub cpu_s: Option<f64>,
    pub peak_rss_bytes: Option<u64>,
    pub peak_rss_mib: Option<f64>,
    pub map_written: bool,
    /// The engine's own counters (empty for the odometry baseline).
    pub engine_stats: serde_json::Value,
    /// Why there is no map, when there is none.
    pub map_note: Option<String>,
    pub log: LogMeta,
    pub out_dir: PathBuf,
}

/// One pose per scan, in scan order.
#[derive(Debug, Clone, Default)]
pub struct TrajectoryResult {
    pub stamps_ns: Vec<u64>,
    pub poses: Vec<Pose2>,
}

fn progress_bar(len: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} scans ({per_sec}, eta {eta})",
    ) {
        bar.set_style(style);
    }
    bar
}

fn run_odometry_only(
    log: &SensorLog,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<TrajectoryResult> {
    let odometry: Vec<OdometryInput> = log.odometry().copied().collect();
    anyhow::ensure!(
        !odometry.is_empty(),
        "{}: the log has no odometry",
        log.meta.source.display()
    );
    let mut out = TrajectoryResult::default();
    // Interpolate at the (repaired) stamps the events carry; report the log's own stamps.
    for (scan, &stamp_ns) in log.scans().zip(&log.scan_stamps_ns) {
        let pose = odometry::interpolate(&odometry, scan.stamp_ns)
            .context("odometry interpolation failed")?;
        out.stamps_ns.push(stamp_ns);
        out.poses.push(pose);
        bar.inc(1);
    }
    Ok(out)
}

/// The engine options: the shipped defaults, or a TOML file.
///
/// # Errors
/// Unreadable file or invalid options (the message names the file).
pub fn slam_options(config: Option<&Path>) -> anyhow::Result<meshslam_slam::options::SlamOptions> {
    match config {
        None => Ok(meshslam_slam::options::SlamOptions::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            meshslam_slam::options::SlamOptions::from_toml_str(&text)
                .with_context(|| format!("{}", p.display()))
        }
    }
}

/// Options of type `T` from a JSON file (missing keys take `T`'s defaults when `T` says
/// so), or `T::default()` without one; `what` names them in the error ("merge options").
///
/// # Errors
/// Unreadable file or invalid options (the message names the file).
pub fn json_options<T: serde::de::DeserializeOwned + Default>(
    path: Option<&Path>,
    what: &str,
) -> anyhow::Result<T> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: invalid {what}", path.display()))
}

/// Default output folder for an input: `out/<stem>`.
#[must_use]
pub fn default_out_dir(input: &Path) -> PathBuf {
    let stem = input.file_name().and_then(|n| n.to_str()).unwrap_or("log");
    let stem = stem.trim_end_matches(".gz");
    let stem = Path::new(stem)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(stem);
    Path::new("out").join(stem)
}

/// The log and the relations of a run, read once (a multi-seed run reuses them).
pub(crate) struct Inputs {
    pub log: SensorLog,
    pub relations: Option<Vec<relations::Relation>>,
    pub read_wall_s: f64,
}

/// Reads and cuts the log and reads the relations.
///
/// # Errors
/// Unreadable input or relations, a log without scans.
pub(crate) fn read_inputs(args: &SlamArgs) -> anyhow::Result<Inputs> {
    let started = Instant::now();
    let relations = match &args.relations {
        Some(p) => Some(relations::read_relations(p)?),
        None => None,
    };
    let mut log = dataset::read_log(
        &args.input,
        ReadOptions {
            skip_malformed: args.skip_malformed,
            order: args.order,
        },
    )?;
    log.skip_scans(args.skip_scans);
    if let Some(n) = args.max_scans {
        log.truncate_to_scans(n);
    }
    anyhow::ensure!(
        log.meta.num_scans > 0,
        "{}: no laser scans in the log (formats read: ROS 1 bag LaserScan; CARMEN FLASER, ROBOTLASER1, RAWLASER1)",
        args.input.display()
    );
    if log.meta.skipped_count > 0 {
        tracing::warn!(
            skipped = log.meta.skipped_count,
            "skipped malformed records"
        );
    }
    let read_wall_s = started.elapsed().as_secs_f64();
    tracing::info!(
        scans = log.meta.num_scans,
        odometry = log.meta.num_odometry,
        read_wall_s,
        laser = %log.meta.laser_offset_source,
        "log read"
    );
    Ok(Inputs {
        log,
        relations,
        read_wall_s,
    })
}

/// Runs the command (one seed; `--seeds` goes through [`seeds::run`]).
///
/// # Errors
/// Unreadable input or relations, engine errors, unwritable outputs.
pub fn run(args: &SlamArgs) -> anyhow::Result<SlamRunReport> {
    let started = Instant::now();
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&args.input));
    let inputs = read_inputs(args)?;
    run_seed(args, &inputs, args.seed, &out_dir, started)
}

/// One engine run of the read inputs with `seed`, outputs into `out_dir`.
pub(crate) fn run_seed(
    args: &SlamArgs,
    inputs: &Inputs,
    seed: u64,
    out_dir: &Path,
    started: Instant,
) -> anyhow::Result<SlamRunReport> {
    let (log, relations, read_wall_s) = (&inputs.log, &inputs.relations, inputs.read_wall_s);
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    let engine_started = Instant::now();
    let bar = progress_bar(log.meta.num_scans);
    let (engine, trajectory, map, map_note, engine_stats) = if args.odometry_only {
        let t = run_odometry_only(log, &bar)?;
        let note = Some("odometry-only baseline builds no map".to_owned());
        (
            "odometry-only".to_owned(),
            t,
            None,
            note,
            serde_json::json!({}),
        )
    } else {
        let options = slam_options(args.config.as_deref())?;
        let run = engine::run(log, options, seed, &bar)?;
        let note = run
            .map
            .is_none()
            .then(|| "the engine mapped no cell".to_owned());
        (
            "meshslam".to_owned(),
            run.trajectory,
            run.map,
            note,
            run.stats,
        )
    };
    bar.finish_and_clear();
    let engine_wall_s = engine_started.elapsed().as_secs_f64();

    output::trajectory::write_trajectory(
        &out_dir.join("trajectory.txt"),
        &trajectory.stamps_ns,
        &trajectory.poses,
    )?;
    let map_written = if let Some(map) = &map {
        output::map::write_map_server(out_dir, "map", map)?;
        output::map::write_png(&out_dir.join("map.png"), map)?;
        true
    } else {
        false
    };

    let report_relations = relations.as_ref().map(|r| {
        // The metric wants increasing stamps; an engine emits scans in stamp order already.
        let tolerance_ns = (args.match_tolerance_ms.max(0.0) * 1e6) as u64;
        relations::evaluate(
            Stamped {
                stamps_ns: &trajectory.stamps_ns,
                poses: &trajectory.poses,
            },
            r,
            tolerance_ns,
        )
    });

    let peak = process_stats::peak_rss_bytes();
    let report = SlamRunReport {
        input: args.input.clone(),
        engine,
        scans: trajectory.poses.len(),
        relations_file: args.relations.clone(),
        relations: report_relations,
        runtime_wall_s: started.elapsed().as_secs_f64(),
        read_wall_s,
        engine_wall_s,
        cpu_s: process_stats::cpu_time_s(),
        peak_rss_bytes: peak,
        peak_rss_mib: peak.map(|b| b as f64 / (1024.0 * 1024.0)),
        map_written,
        engine_stats,
        map_note,
        log: log.meta.clone(),
        out_dir: out_dir.to_path_buf(),
    };
    output::metrics_json::write_json(&out_dir.join("metrics.json"), &report)?;
    Ok(report)
}

/// Prints the end-of-run summary table to stdout.
pub fn print_summary(report: &SlamRunReport) {
    summary::print(report);
}

/// Scan stamps of a log in order (for tests and tools).
#[must_use]
pub fn scan_stamps(log: &SensorLog) -> Vec<u64> {
    log.events
        .iter()
        .filter_map(|e| match e {
            SensorEvent::Laser(l) => Some(l.stamp_ns),
            _ => None,
        })
        .collect()
}
