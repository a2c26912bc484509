//! meshslam-sim: the simulator and its tools.

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "meshslam-sim", version, about = "meshslam simulator and tools")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Replay a dataset log through SLAM, score it against ground-truth relations and write
    /// trajectory.txt, map.pgm/yaml/png and metrics.json.
    Slam(meshslam_sim::slam_cmd::SlamArgs),
    /// Run the landmark FastSLAM filter on each MR.CLAM robot alone; ATE vs odometry.
    Landmark(meshslam_sim::landmark_cmd::LandmarkArgs),
    /// Cut a log into consecutive segments run as robots with unknown start poses, merge
    /// their sub-maps and score the merged trajectory next to the single-robot run.
    Merge(meshslam_sim::merge_cmd::MergeArgs),
    /// Run a simulated search-and-rescue mission in lockstep: N robots exploring a site
    /// with the agent's own core, a radio-driven mesh, a report (the default when no
    /// subcommand is given).
    Mission(meshslam_sim::mission::MissionArgs),
    /// Soak and load (issue 8): N robots and R relays in lockstep for a long simulated
    /// time with a steady stream of console commands; memory over time, commands and
    /// sub-maps accounted for.
    Soak(meshslam_sim::soak::SoakArgs),
    /// Generate simulated sites (map_server YAML + PNG + TOML marks).
    World(meshslam_sim::world::cmd::WorldArgs),
    /// On the host, as root: apply the link table a compose mission's simulator writes
    /// (`mission --links-out`) to the containers' mesh interfaces, per pair of nodes
    /// (netem, else nftables drop + HTB rate).
    ImpairFollow(meshslam_sim::impair::follow::FollowArgs),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Slam(args)) if args.seeds.is_some() => {
            let report = meshslam_sim::slam_cmd::seeds::run(&args)?;
            meshslam_sim::slam_cmd::seeds::print_summary(&report);
            Ok(())
        }
        Some(Command::Slam(args)) => {
            let report = meshslam_sim::slam_cmd::run(&args)?;
            meshslam_sim::slam_cmd::print_summary(&report);
            Ok(())
        }
        Some(Command::Landmark(args)) => {
            meshslam_sim::landmark_cmd::print_summary(&meshslam_sim::landmark_cmd::run(&args)?);
            Ok(())
        }
        Some(Command::Merge(args)) => {
            meshslam_sim::merge_cmd::print_summary(&meshslam_sim::merge_cmd::run(&args)?);
            Ok(())
        }
        Some(Command::Mission(args)) => meshslam_sim::mission::run(&args),
        Some(Command::Soak(args)) => meshslam_sim::soak::run(&args),
        Some(Command::World(args)) => meshslam_sim::world::cmd::run(&args).map(|_| ()),
        Some(Command::ImpairFollow(args)) => meshslam_sim::impair::follow::run(&args),
        // The main job: the default mission, no arguments needed.
        None => meshslam_sim::mission::run(&meshslam_sim::mission::MissionArgs::default()),
    }
}
