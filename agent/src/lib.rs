//! meshslam-agent: the robot agent library (the binary is a thin wrapper).
//!
//! One agent runs on every robot: it joins the Zenoh mesh (peer, or router when the robot
//! carries a relay), declares its liveliness token, publishes scan, odometry, gyro, pose
//! and status at configured rates from a [`drive::SensorDriver`], listens to the other
//! robots, and obeys commands on its own `cmd` key (teleop under a deadman, latching
//! e-stop). [`run`] drives it in-process (tests, the simulator); `src/main.rs` is glue.

pub mod clock;
pub mod command;
pub mod config;
pub mod drive;
pub mod error;
mod ingest;
pub mod node;
pub mod ratelimit;
mod runner;
pub mod stats;
pub mod store;

pub use clock::{Clock, ManualClock, SystemClock};
pub use config::{AgentArgs, AgentConfig};
pub use error::AgentError;
pub use runner::{NodeSlot, RunOptions, run};
pub use stats::{AgentStats, StatsSnapshot};
