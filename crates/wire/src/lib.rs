//! meshslam-wire: versioned DTOs, key expressions and the one encode/decode pair.
