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
mod relations_metric;
mod relays;
mod robot;
mod sensors;
mod world_files;
mod world_generator;
