//! meshslam-sim: simulator, dataset readers and the SLAM benchmark command.
