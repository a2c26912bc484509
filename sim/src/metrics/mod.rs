//! Accuracy metrics against ground truth.

pub mod ate;
pub mod relations;
