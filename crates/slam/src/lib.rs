//! meshslam-slam: the SLAM algorithms, pure.
//!
//! Invariant: this crate does no I/O, spawns no tasks (rayon's data parallelism is the only
//! concurrency), reads no clock and uses no unseeded randomness. Time (`stamp_ns`) and seeds
//! are parameters. It never depends on zenoh, tokio or axum.

pub mod explore;
pub mod grid;
pub mod landmark;
pub mod likelihood;
pub mod local_slam;
pub mod loop_closure;
pub mod matching;
pub mod merge;
pub mod motion;
pub mod ooi;
pub mod options;
pub mod particle_filter;
pub mod pose;
pub mod pose_graph;
pub mod render;
pub mod scan;
pub mod sensor;
pub mod slam;
pub mod submap;

pub use pose::{Pose2, normalize_angle};
pub use sensor::{GyroInput, LaserScanInput, OdometryInput, SonarInput};
