//! meshslam-slam: the SLAM algorithms, pure.
//!
//! Invariant: this crate does no I/O, spawns no tasks (rayon's data parallelism is the only
//! concurrency), reads no clock and uses no unseeded randomness. Time (`stamp_ns`) and seeds
//! are parameters. It never depends on zenoh, tokio or axum.

pub mod landmark;
pub mod pose;
pub mod pose_graph;
pub mod sensor;

pub use pose::{Pose2, normalize_angle};
pub use sensor::{GyroInput, LaserScanInput, OdometryInput, SonarInput};
