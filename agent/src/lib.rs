//! meshslam-agent: the robot agent library (the binary is a thin wrapper).
