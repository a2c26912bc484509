//! meshslam-sim: simulator, dataset readers and the SLAM benchmark command.

pub mod dataset;
pub mod landmark_cmd;
pub mod merge_cmd;
pub mod metrics;
pub mod mission;
pub mod output;
pub mod slam_cmd;
