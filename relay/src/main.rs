//! `meshslam-relay`: parse flags, load the layered config, route until SIGINT/SIGTERM.
//! Exit codes: 0 clean stop, 2 bad config or endpoint, 1 otherwise.

use std::process::ExitCode;

use clap::Parser;
use meshslam_relay::{RelayArgs, app, run, signals};

fn main() -> ExitCode {
    let args = RelayArgs::parse();
    app::main("meshslam-relay", args.load(), args.print_config, |config| {
        run(config, signals::shutdown_signal())
    })
}
