//! meshslam-relay: the relay router library (the binary is a thin wrapper).
//!
//! A relay is a Zenoh router (see [`mesh`] for why the mesh needs routers and how their
//! regions are set up), with a liveliness token `alive/relay/<id>` and link telemetry on
//! `relay/<id>/telemetry` every `telemetry_period_ms`. [`mesh`], [`layers`], [`config::MeshArgs`],
//! [`app`] and [`error`] are shared with the agent, which opens its session the same way.

pub mod app;
pub mod config;
pub mod error;
pub mod layers;
pub mod mesh;
pub mod pki;
mod runner;
pub mod signals;
pub mod telemetry;

pub use config::{RelayArgs, RelayCommand, RelayConfig};
pub use error::{ConfigError, RunError};
pub use runner::run;
