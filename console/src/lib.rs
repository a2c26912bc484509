//! meshslam-console: the remote control centre (the binary is a thin wrapper).
//!
//! The console joins the mesh (as a client of a relay, by default), keeps a live picture of
//! the mission ([`state`]) fed by the robots' status, pose, scan, link, relay and object
//! streams ([`mesh`]; raw scans only on demand, scans and poses sampled, [`sampling`]), and serves the operator's web UI and its JSON/SSE API ([`http`]).
//! Anything that moves a robot needs an operator login ([`auth`]); commands carry a short
//! expiry so a robot stops when commands stop (deadman), and are rate limited.
//! `--record` writes what arrives from the mesh into MCAP ([`record`]); `replay` feeds such
//! a file back into the console. A Foxglove WebSocket server ([`foxglove_bridge`]) and
//! exports ([`export`]: objects as CSV/GeoJSON, the mission report) serve other tools.

pub mod auth;
pub mod config;
pub mod coverage;
pub mod error;
pub mod export;
pub mod foxglove_bridge;
pub mod http;
pub mod map;
pub mod mesh;
pub mod pacing;
pub mod record;
mod runner;
pub mod sampling;
pub mod state;
pub mod takers;
mod web;

pub use config::{ConsoleArgs, ConsoleConfig};
pub use error::ConsoleError;
pub use runner::{Feeder, RunOptions, Running, replay, run, start, start_fed, start_replay};
