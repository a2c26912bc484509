//! `meshslam-console`: parse flags, load the layered config, serve until SIGINT/SIGTERM.
//! Exit codes: 0 clean stop, 2 bad config / unreachable endpoint, 1 otherwise.

use std::io::BufRead;
use std::process::ExitCode;

use clap::Parser;
use meshslam_console::config::ConsoleCommand;
use meshslam_console::{ConsoleArgs, RunOptions, run};
use tracing_subscriber::EnvFilter;

fn hash_password() -> ExitCode {
    eprintln!("password (one line on standard input):");
    let mut line = String::new();
    if let Err(err) = std::io::stdin().lock().read_line(&mut line) {
        eprintln!("meshslam-console: cannot read the password: {err}");
        return ExitCode::from(2);
    }
    let password = line.trim_end_matches(['\r', '\n']);
    if password.len() < 8 {
        eprintln!("meshslam-console: use a password of at least 8 characters");
        return ExitCode::from(2);
    }
    match meshslam_console::auth::hash_password(password) {
        Ok(hash) => {
            println!("{hash}");
            ExitCode::SUCCESS
        }
        Err(err) => {
            eprintln!("meshslam-console: {err}");
            ExitCode::from(1)
        }
    }
}

fn main() -> ExitCode {
    let args = ConsoleArgs::parse();
    if let Some(ConsoleCommand::HashPassword) = args.command {
        return hash_password();
    }
    let config = match args.load() {
        Ok(c) => c,
        Err(err) => {
            eprintln!("meshslam-console: {err}");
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
                eprintln!("meshslam-console: {err}");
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
        .thread_name("console-rt")
        .build()
    {
        Ok(rt) => rt,
        Err(err) => {
            eprintln!("meshslam-console: cannot start the async runtime: {err}");
            return ExitCode::from(1);
        }
    };
    let result = runtime.block_on(run(
        config,
        RunOptions::default(),
        meshslam_relay::signals::shutdown_signal(),
    ));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            tracing::error!(%err, "console failed");
            eprintln!("meshslam-console: {err}");
            ExitCode::from(err.exit_code())
        }
    }
}
