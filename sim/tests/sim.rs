//! meshslam-sim integration tests (one binary; one module per topic).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod carmen_reader;
mod datasets;
mod end_to_end;
mod head_on;
mod hostile;
mod impair;
mod landmark;
mod merge;
mod mission;
mod realtime;
mod relations_metric;
mod relays;
mod robot;
mod sensors;
mod soak;
mod wall_contact;
mod world_files;
mod world_generator;

/// The real-time tests pace the simulator by the wall clock, so they run alone (write);
/// the CPU-heavy lockstep missions take it shared (read) and wait while one runs. On two
/// cores a lockstep mission beside a real-time one made the latter fall behind.
pub static WALL_CLOCK: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());
