//! `meshslam-agent`: parse flags, load the layered config, run until SIGINT/SIGTERM.
//! Exit codes: 0 clean stop, 2 bad config / drive file / unreachable endpoint, 1 otherwise.

use std::process::ExitCode;

use clap::Parser;
use meshslam_agent::{AgentArgs, AgentError, RunOptions, run};
use meshslam_relay::{app, signals};

fn main() -> ExitCode {
    let args = AgentArgs::parse();
    app::main(
        "meshslam-agent",
        args.load(),
        args.print_config,
        |config| async move {
            let stats = run(config, RunOptions::default(), signals::shutdown_signal()).await?;
            tracing::info!(?stats, "clean shutdown");
            Ok::<(), AgentError>(())
        },
    )
}
