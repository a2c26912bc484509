//! The payload DTOs. Wire types are versioned data, not the algorithms' structs.

pub mod assignment;
pub mod bus;
pub mod command;
pub mod landmark;
pub mod link;
pub mod map;
pub mod mark;
pub mod ooi;
pub mod pose;
pub mod relay;
pub mod replication;
pub mod sensor;
pub mod status;
pub mod submap;
