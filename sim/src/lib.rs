//! meshslam-sim: simulator, dataset readers and the SLAM benchmark command.

pub mod dataset;
pub mod landmark_cmd;
pub mod metrics;
pub mod mission;
pub mod output;
pub mod robot;
pub mod sensors;
pub mod slam_cmd;
pub mod world;
