//! `meshslam-relay`: parse flags, load the layered config, route until SIGINT/SIGTERM.
//! Exit codes: 0 clean stop, 2 bad config or endpoint, 1 otherwise.

use std::process::ExitCode;

use clap::Parser;
use meshslam_relay::{RelayArgs, layers, run, signals};
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let args = RelayArgs::parse();
    let config = match args.load() {
        Ok(c) => c,
        Err(err) => {
            eprintln!("meshslam-relay: {err}");
            return ExitCode::from(2);
        }
    };
    if args.print_config {
        return match layers::to_toml(&config) {
            Ok(text) => {
                print!("{text}");
                ExitCode::SUCCESS
            }
            Err(err) => {
                eprintln!("meshslam-relay: {err}");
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
        .thread_name("relay-rt")
        .build()
    {
        Ok(rt) => rt,
        Err(err) => {
            eprintln!("meshslam-relay: cannot start the async runtime: {err}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(run(config, signals::shutdown_signal())) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            tracing::error!(%err, "relay failed");
            eprintln!("meshslam-relay: {err}");
            ExitCode::from(err.exit_code())
        }
    }
}
