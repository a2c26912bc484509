//! meshslam-sim: simulator, dataset readers and the SLAM benchmark command.

pub mod dataset;
pub mod impair;
pub mod landmark_cmd;
pub mod merge_cmd;
pub mod metrics;
pub mod mission;
pub mod output;
pub mod radio;
pub mod realtime;
pub mod robot;
pub mod scenario;
pub mod sensors;
pub mod slam_cmd;
pub mod soak;
pub mod world;
