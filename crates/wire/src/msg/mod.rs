//! The payload DTOs. Wire types are versioned data, not the algorithms' structs.

pub mod command;
pub mod link;
pub mod ooi;
pub mod pose;
pub mod relay;
pub mod sensor;
pub mod status;
pub mod submap;
