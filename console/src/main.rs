//! `meshslam-console`: parse flags, load the layered config, serve until SIGINT/SIGTERM.
//! Exit codes: 0 clean stop, 2 bad config / unreachable endpoint, 1 otherwise.

use std::io::BufRead;
use std::process::ExitCode;

use clap::Parser;
use meshslam_console::config::ConsoleCommand;
use meshslam_console::{ConsoleArgs, RunOptions, replay, run};
use meshslam_relay::{app, signals};

/// `hash-password`: one line from standard input, its Argon2id hash on standard output.
fn hash_password() -> ExitCode {
    eprintln!("password (one line on standard input):");
    let mut line = String::new();
    if let Err(err) = std::io::stdin().lock().read_line(&mut line) {
        eprintln!("meshslam-console: cannot read the password: {err}");
        return ExitCode::from(2);
    }
    let password = line.trim_end_matches(['\r', '\n']);
    if password.chars().count() < 8 {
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
    match &args.command {
        Some(ConsoleCommand::HashPassword) => return hash_password(),
        Some(ConsoleCommand::Replay { file, speed }) => {
            let (file, speed) = (file.clone(), *speed);
            return app::main(
                "meshslam-console",
                args.load(),
                args.print_config,
                |config| {
                    replay(
                        config,
                        RunOptions::default(),
                        file,
                        speed,
                        signals::shutdown_signal(),
                    )
                },
            );
        }
        None => {}
    }
    app::main(
        "meshslam-console",
        args.load(),
        args.print_config,
        |config| run(config, RunOptions::default(), signals::shutdown_signal()),
    )
}
