//! meshslam-relay: the relay router library (the binary is a thin wrapper).
