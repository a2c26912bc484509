//! meshslam-sim integration tests (one binary; one module per topic).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod carmen_reader;
mod datasets;
mod end_to_end;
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
mod world_files;
mod world_generator;
