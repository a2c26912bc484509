//! meshslam-wire: versioned DTOs, key expressions and the one encode/decode pair.
//!
//! Every message on the mesh is an [`Envelope`] (protocol version, kind, sender, per-sender
//! sequence number, stamp, payload) encoded with postcard by [`encode`] and read back by
//! [`decode`], which rejects oversize input, unknown versions, the wrong kind, trailing
//! bytes and invalid field values with a typed [`WireError`], and never panics.
//! Key expressions are built and parsed only by [`keys`]. See `docs/wire.md`.

mod any;
mod bytes_serde;
pub mod chunking;
mod delta_serde;
pub mod envelope;
pub mod error;
pub mod ids;
pub mod keys;
pub mod msg;
pub mod samples;
pub mod seq;
mod validate;

pub use any::{AnyMessage, decode_any};
pub use chunking::{Assembler, Insert, Submap, reassemble, split};
pub use envelope::{
    Envelope, Header, Message, MessageKind, decode, decode_cobs, encode, encode_cobs, peek_header,
};
pub use error::{ChunkError, WireError};
pub use ids::{MissionId, NodeId, RobotId, Role};
pub use msg::assignment::{AssignedGoal, FrontierAssignment};
pub use msg::bus::{CameraBlob, MotionRequest, SensorFrame};
pub use msg::command::{Command, MissionCommand};
pub use msg::landmark::{LandmarkMap, SharedLandmark};
pub use msg::link::LinkQuality;
pub use msg::map::{
    ConstraintList, ConstraintStatus, GlobalMapSummary, GlobalMapTile, ListedConstraint,
    RobotPlacement, TileRef,
};
pub use msg::mark::{MapMark, MarkKind};
pub use msg::ooi::{ObjectOfInterest, OoiKind, OoiStatus};
pub use msg::pose::{Frame, PoseEstimate};
pub use msg::relay::{Neighbour, RelayTelemetry, WhatAmI};
pub use msg::replication::{
    ConstraintDecision, HeldRanges, SeqRange, SubmapIndex, SubmapRequest, SubmapWant,
};
pub use msg::sensor::{Gyro, LaserScan, Odometry, Sonar, SonarLayout, SonarMount};
pub use msg::status::{LinkSummary, MapVersion, Mode, RobotRole, Status};
pub use msg::submap::{SubmapChunk, SubmapGeometry, SubmapId};
pub use seq::{SeqEvent, SeqTracker};

/// The protocol version this build speaks (see the versioning rule in [`envelope`]).
pub const PROTOCOL_VERSION: u16 = 5;
/// Hard cap on any encoded envelope, checked by [`encode`] and first thing in [`decode`].
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;
