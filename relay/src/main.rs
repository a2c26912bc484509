//! `meshslam-relay`: parse flags, load the layered config, route until SIGINT/SIGTERM; or
//! `meshslam-relay pki ...` (the mission PKI, see docs/security.md).
//! Exit codes: 0 clean stop, 2 bad config or endpoint (or bad PKI input), 1 otherwise.

use std::process::ExitCode;
use std::time::SystemTime;

use clap::Parser;
use meshslam_relay::pki::cli::{PkiCommand, exit_code, run as run_pki};
use meshslam_relay::{RelayArgs, RelayCommand, app, run, signals};

fn main() -> ExitCode {
    let args = RelayArgs::parse();
    if let Some(RelayCommand::Pki(command)) = &args.command {
        return pki_main(command);
    }
    app::main("meshslam-relay", args.load(), args.print_config, |config| {
        run(config, signals::shutdown_signal())
    })
}

fn pki_main(command: &PkiCommand) -> ExitCode {
    match run_pki(command, SystemTime::now()) {
        Ok(written) => {
            let until = time::OffsetDateTime::from(written.not_after).date();
            println!(
                "{}: wrote {} and {} (key mode 0600), valid until {until}",
                written.common_name,
                written.cert.display(),
                written.key.display()
            );
            ExitCode::SUCCESS
        }
        Err(err) => {
            eprintln!("meshslam-relay pki: {err}");
            ExitCode::from(exit_code(&err))
        }
    }
}
