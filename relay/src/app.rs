//! The `main` every meshslam node binary shares: the layered config (exit code 2 when it
//! is bad), `--print-config`, tracing to stderr (`RUST_LOG`, default `info,zenoh=warn`), a
//! named multi-thread runtime, and the run's error mapped to its exit code.

use std::future::Future;
use std::process::ExitCode;

use serde::Serialize;
use tracing_subscriber::EnvFilter;

use crate::error::{ConfigError, RunError};
use crate::layers;

/// An error that knows the process exit code it stands for.
pub trait ExitCodeError: std::fmt::Display {
    fn exit_code(&self) -> u8;
}

impl ExitCodeError for RunError {
    fn exit_code(&self) -> u8 {
        RunError::exit_code(self)
    }
}

/// Runs binary `bin` (e.g. `meshslam-relay`): `loaded` is its effective config (or why
/// there is none); with `print_config` it prints the config as TOML and exits 0; otherwise
/// `run` is driven to completion on a fresh runtime (`run` waits for its own shutdown
/// signal, see [`crate::signals`]).
pub fn main<C, E, F, Fut>(
    bin: &str,
    loaded: Result<C, ConfigError>,
    print_config: bool,
    run: F,
) -> ExitCode
where
    C: Serialize,
    E: ExitCodeError,
    F: FnOnce(C) -> Fut,
    Fut: Future<Output = Result<(), E>>,
{
    let config = match loaded {
        Ok(c) => c,
        Err(err) => {
            eprintln!("{bin}: {err}");
            return ExitCode::from(2);
        }
    };
    if print_config {
        return match layers::to_toml(&config) {
            Ok(text) => {
                print!("{text}");
                ExitCode::SUCCESS
            }
            Err(err) => {
                eprintln!("{bin}: {err}");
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
    let thread_name = format!("{}-rt", bin.trim_start_matches("meshslam-"));
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name(thread_name)
        .build()
    {
        Ok(rt) => rt,
        Err(err) => {
            eprintln!("{bin}: cannot start the async runtime: {err}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(run(config)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            tracing::error!(%err, "{bin} failed");
            eprintln!("{bin}: {err}");
            ExitCode::from(err.exit_code())
        }
    }
}
