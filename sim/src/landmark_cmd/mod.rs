//! `meshslam-sim landmark DIR [--robot N|all] [--out DIR]`: runs the FastSLAM landmark
//! filter on each MR.CLAM robot alone, scores it and odometry dead reckoning with the ATE
//! against the motion-capture ground truth, and writes trajectories and `metrics.json`.
//!
//! Single-robot mode: detections of the other robots (subjects 1-5) are not used, only
//! counted; issue 4's cooperative mode is where they become inter-robot constraints.

mod robot;
mod summary;

pub use robot::{RobotRun, run_robot};

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use meshslam_slam::landmark::LandmarkSlamOptions;

use crate::dataset::mrclam::{self, NUM_ROBOTS};
use crate::output;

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
}

/// Everything the command measured, also written as `metrics.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LandmarkReport {
    pub dir: PathBuf,
    pub seed: u64,
    pub num_particles: usize,
    pub proposal: String,
    pub robots: Vec<RobotRun>,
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
    let mut options = match &args.options {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            serde_json::from_str::<LandmarkSlamOptions>(&text)
                .with_context(|| format!("{}: invalid landmark options", path.display()))?
        }
        None => LandmarkSlamOptions::default(),
    };
    if let Some(n) = args.particles {
        options.num_particles = n;
    }
    let mut runs = Vec::new();
    for robot in &dataset.robots {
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
    let peak = crate::slam_cmd::process_stats::peak_rss_bytes();
    let report = LandmarkReport {
        dir: args.dir.clone(),
        seed: args.seed,
        num_particles: options.num_particles,
        proposal: format!("{:?}", options.proposal),
        robots: runs,
        runtime_wall_s: started.elapsed().as_secs_f64(),
        peak_rss_mib: peak.map(|b| b as f64 / (1024.0 * 1024.0)),
        out_dir: out_dir.clone(),
    };
    output::metrics_json::write_json(&out_dir.join("metrics.json"), &report)?;
    Ok(report)
}

/// Prints the per-robot table to stdout.
pub fn print_summary(report: &LandmarkReport) {
    summary::print(report);
}
