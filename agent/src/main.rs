//! `meshslam-agent`: parse flags, load the layered config, run until SIGINT/SIGTERM.
//! Exit codes: 0 clean stop, 2 bad config / drive file / unreachable endpoint, 1 otherwise.

use std::process::ExitCode;

use clap::Parser;
use meshslam_agent::{AgentArgs, RunOptions, run};
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let args = AgentArgs::parse();
    let config = match args.load() {
        Ok(c) => c,
        Err(err) => {
            eprintln!("meshslam-agent: {err}");
            return ExitCode::from(2);
        }
    };
    if args.print_config {
        return match meshslam_relay::layers::to_toml(&config) {
            Ok(text) => {
                print!("{text}");
                ExitCode::SUCCESS
            }
            Err(err) => {
                eprintln!("meshslam-agent: {err}");
                ExitCode::from(2)
            }
        };
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("agent-rt")
        .build()
    {
        Ok(rt) => rt,
        Err(err) => {
            eprintln!("meshslam-agent: cannot start the async runtime: {err}");
            return ExitCode::from(1);
        }
    };
    let result = runtime.block_on(run(
        config,
        RunOptions::default(),
        meshslam_relay::signals::shutdown_signal(),
    ));
    match result {
        Ok(stats) => {
            tracing::info!(?stats, "clean shutdown");
            ExitCode::SUCCESS
        }
        Err(err) => {
            tracing::error!(%err, "agent failed");
            eprintln!("meshslam-agent: {err}");
            ExitCode::from(err.exit_code())
        }
    }
}
