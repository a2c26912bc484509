//! meshslam-console: the remote control centre (the binary is a thin wrapper).
//!
//! The console joins the mesh (as a client of a relay, by default), keeps a live picture of
//! the mission ([`state`]) fed by the robots' status, pose, scan, link, relay and object
//! streams ([`mesh`]), and serves the operator's web UI and its JSON/SSE API ([`http`]).
//! Anything that moves a robot needs an operator login ([`auth`]); commands carry a short
//! expiry so a robot stops when commands stop (deadman), and are rate limited.

pub mod auth;
pub mod config;
pub mod http;
pub mod mesh;
mod runner;
pub mod state;
mod web;

pub use config::{ConsoleArgs, ConsoleConfig};
pub use runner::{RunOptions, Running, run, start};
