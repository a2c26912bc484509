//! `meshslam-sim landmark DIR [--robot N|all] [--out DIR] [--mode alone|together|both]`:
//! runs the FastSLAM landmark filter on each MR.CLAM robot alone and/or all robots together
//! sharing their landmark maps through a simulated mesh (issue 4, [`together`]), scores it
//! and odometry dead reckoning with the ATE against the motion-capture ground truth, and
//! writes trajectories and `metrics.json`.
//!
//! Detections of the other robots (subjects 1-5) are counted, not used, in both modes
//! (inter-robot range-bearing constraints would be the next step).

mod robot;
mod summary;
pub mod together;

pub use robot::{RobotRun, run_robot};
pub use together::{ExchangeOptions, RobotTraffic, TogetherRun, run_together};

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use meshslam_slam::landmark::{FusionRule, LandmarkSlamOptions};

use crate::dataset::mrclam::{self, NUM_ROBOTS};
use crate::output;

/// Which runs the command makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Each robot alone.
    #[default]
    Alone,
    /// All robots together, sharing landmark maps (needs `--robot all`).
    Together,
    /// Both, side by side.
    Both,
}

/// How a receiver fuses the landmark estimates of other robots with its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum FusionArg {
    /// Information sum (exact for independent estimates).
    Independent,
    /// Covariance intersection (consistent for any correlation, conservative).
    #[default]
    Ci,
}

impl From<FusionArg> for FusionRule {
    fn from(f: FusionArg) -> Self {
        match f {
            FusionArg::Independent => FusionRule::Independent,
            FusionArg::Ci => FusionRule::CovarianceIntersection,
        }
    }
}

/// Arguments of the `landmark` subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct LandmarkArgs {
    /// An MR.CLAM run folder (e.g. MRCLAM_Dataset6).
    pub dir: PathBuf,
    /// Which robot: 1-5, or `all`.
    #[arg(long, default_value = "all")]
    pub robot: String,
    /// Output folder (default: out/<folder name>-landmark).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the filter's random streams.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of particles (default: the shipped default options).
    #[arg(long)]
    pub particles: Option<usize>,
    /// Filter options as JSON (fields of `LandmarkSlamOptions`; missing ones keep their
    /// defaults), for experiments. The defaults are the shipped parameter set.
    #[arg(long)]
    pub options: Option<PathBuf>,
    /// Alone (each robot by itself), together (landmarks shared through the mesh) or both.
    #[arg(long, value_enum, default_value_t = Mode::Alone)]
    pub mode: Mode,
    /// Together: log time between two publications of a robot's landmark map.
    #[arg(long, default_value_t = 1.0)]
    pub exchange_period_s: f64,
    /// Together: probability that a receiver misses a message (seeded).
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Together: how received estimates are fused with a robot's own.
    #[arg(long, value_enum, default_value_t = FusionArg::Ci)]
    pub fusion: FusionArg,
}

impl LandmarkArgs {
    /// The defaults of every option, for `dir`.
    #[must_use]
    pub fn new(dir: PathBuf) -> Self {
        Self {
            dir,
            robot: "all".to_owned(),
            out: None,
            seed: 0,
            particles: None,
            options: None,
            mode: Mode::Alone,
            exchange_period_s: 1.0,
            loss: 0.0,
            fusion: FusionArg::Ci,
        }
    }

    #[must_use]
    pub fn exchange(&self) -> ExchangeOptions {
        ExchangeOptions {
            period_s: self.exchange_period_s,
            loss_fraction: self.loss,
            fusion: self.fusion.into(),
        }
    }
}

/// One robot alone and together, side by side (start-aligned and best-fit ATE RMSE, m).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct RobotComparison {
    pub robot: u32,
    pub ate_alone_start_aligned_m: Option<f64>,
    pub ate_together_start_aligned_m: Option<f64>,
    pub ate_alone_best_fit_m: Option<f64>,
    pub ate_together_best_fit_m: Option<f64>,
    pub landmark_rmse_alone_m: Option<f64>,
    pub landmark_rmse_together_m: Option<f64>,
    pub bytes_sent: u64,
}

/// Everything the command measured, also written as `metrics.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LandmarkReport {
    pub dir: PathBuf,
    pub seed: u64,
    pub num_particles: usize,
    pub proposal: String,
    pub mode: Mode,
    /// The runs alone (empty in `--mode together`).
    pub robots: Vec<RobotRun>,
    /// The cooperative run (`--mode together|both`).
    pub together: Option<TogetherRun>,
    /// Per robot, alone vs together (`--mode both`).
    pub comparison: Vec<RobotComparison>,
    pub runtime_wall_s: f64,
    pub peak_rss_mib: Option<f64>,
    pub out_dir: PathBuf,
}

fn parse_robots(text: &str) -> anyhow::Result<Vec<u32>> {
    if text.eq_ignore_ascii_case("all") {
        return Ok((1..=NUM_ROBOTS).collect());
    }
    let n: u32 = text
        .parse()
        .ok()
        .filter(|n| (1..=NUM_ROBOTS).contains(n))
        .with_context(|| {
            format!("--robot: `{text}` is neither `all` nor a robot number 1-{NUM_ROBOTS}")
        })?;
    Ok(vec![n])
}

/// Runs the command.
///
/// # Errors
/// Unreadable dataset, filter errors, unwritable outputs.
pub fn run(args: &LandmarkArgs) -> anyhow::Result<LandmarkReport> {
    let started = Instant::now();
    let robots = parse_robots(&args.robot)?;
    if args.mode != Mode::Alone {
        anyhow::ensure!(
            robots.len() == NUM_ROBOTS as usize,
            "--mode together|both runs every robot: drop --robot {}",
            args.robot
        );
        together::validate(&args.exchange())?;
    }
    let name = args
        .dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("mrclam");
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{name}-landmark")));
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    let dataset = mrclam::read_dataset(&args.dir, &robots)?;
    let mut options: LandmarkSlamOptions =
        crate::slam_cmd::json_options(args.options.as_deref(), "landmark options")?;
    if let Some(n) = args.particles {
        options.num_particles = n;
    }
    let mut runs = Vec::new();
    let alone = args.mode != Mode::Together;
    for robot in dataset.robots.iter().filter(|_| alone) {
        let run = run_robot(&dataset, robot, &options, args.seed)
            .with_context(|| format!("robot {}", robot.robot))?;
        run.write_files(&out_dir.join(format!("robot{}", robot.robot)))?;
        tracing::info!(
            robot = robot.robot,
            wall_s = run.filter_wall_s,
            "robot done"
        );
        runs.push(run);
    }
    let together = if args.mode == Mode::Alone {
        None
    } else {
        let run = run_together(&dataset, &options, args.seed, &args.exchange())?;
        for r in &run.robots {
            r.write_files(&out_dir.join("together").join(format!("robot{}", r.robot)))?;
        }
        tracing::info!(exchanges = run.exchanges, "together done");
        Some(run)
    };
    let comparison = match &together {
        Some(t) if args.mode == Mode::Both => compare(&runs, t),
        _ => Vec::new(),
    };
    let peak = crate::slam_cmd::process_stats::peak_rss_bytes();
    let report = LandmarkReport {
        dir: args.dir.clone(),
        seed: args.seed,
        num_particles: options.num_particles,
        proposal: format!("{:?}", options.proposal),
        mode: args.mode,
        robots: runs,
        together,
        comparison,
        runtime_wall_s: started.elapsed().as_secs_f64(),
        peak_rss_mib: peak.map(|b| b as f64 / (1024.0 * 1024.0)),
        out_dir: out_dir.clone(),
    };
    output::metrics_json::write_json(&out_dir.join("metrics.json"), &report)?;
    Ok(report)
}

fn compare(alone: &[RobotRun], together: &TogetherRun) -> Vec<RobotComparison> {
    alone
        .iter()
        .filter_map(|a| {
            let t = together.robots.iter().find(|t| t.robot == a.robot)?;
            let traffic = together.traffic.iter().find(|t| t.robot == a.robot);
            Some(RobotComparison {
                robot: a.robot,
                ate_alone_start_aligned_m: a.filter.map(|f| f.start_aligned.rmse_m),
                ate_together_start_aligned_m: t.filter.map(|f| f.start_aligned.rmse_m),
                ate_alone_best_fit_m: a.filter.map(|f| f.best_fit.rmse_m),
                ate_together_best_fit_m: t.filter.map(|f| f.best_fit.rmse_m),
                landmark_rmse_alone_m: a.landmarks_start_aligned.map(|l| l.rmse_m),
                landmark_rmse_together_m: t.landmarks_start_aligned.map(|l| l.rmse_m),
                bytes_sent: traffic.map_or(0, |t| t.bytes_sent),
            })
        })
        .collect()
}

/// Prints the per-robot table to stdout.
pub fn print_summary(report: &LandmarkReport) {
    summary::print(report);
}
