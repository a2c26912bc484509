//! Decoding without knowing the kind in advance (recorders, the console, diagnostics).

use crate::envelope::{Header, Message, MessageKind, decode, peek_header};
use crate::error::WireError;
use crate::msg::assignment::FrontierAssignment;
use crate::msg::bus::{MotionRequest, SensorFrame};
use crate::msg::command::Command;
use crate::msg::landmark::LandmarkMap;
use crate::msg::link::LinkQuality;
use crate::msg::map::{ConstraintList, GlobalMapSummary, GlobalMapTile};
use crate::msg::mark::MapMark;
use crate::msg::ooi::ObjectOfInterest;
use crate::msg::pose::PoseEstimate;
use crate::msg::relay::RelayTelemetry;
use crate::msg::replication::{ConstraintDecision, SubmapIndex, SubmapRequest};
use crate::msg::sensor::{Gyro, LaserScan, Odometry, Sonar};
use crate::msg::status::Status;
use crate::msg::submap::SubmapChunk;

/// Any payload, tagged by kind.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyMessage {
    LaserScan(LaserScan),
    Odometry(Odometry),
    Gyro(Gyro),
    Sonar(Sonar),
    PoseEstimate(PoseEstimate),
    SubmapChunk(SubmapChunk),
    Status(Status),
    Command(Command),
    LinkQuality(LinkQuality),
    ObjectOfInterest(ObjectOfInterest),
    RelayTelemetry(RelayTelemetry),
    GlobalMapSummary(GlobalMapSummary),
    GlobalMapTile(GlobalMapTile),
    MapMark(MapMark),
    SensorFrame(SensorFrame),
    MotionRequest(MotionRequest),
    SubmapIndex(SubmapIndex),
    SubmapRequest(SubmapRequest),
    ConstraintDecision(ConstraintDecision),
    ConstraintList(ConstraintList),
    FrontierAssignment(FrontierAssignment),
    LandmarkMap(LandmarkMap),
}

impl AnyMessage {
    pub fn kind(&self) -> MessageKind {
        match self {
            AnyMessage::LaserScan(_) => LaserScan::KIND,
            AnyMessage::Odometry(_) => Odometry::KIND,
            AnyMessage::Gyro(_) => Gyro::KIND,
            AnyMessage::Sonar(_) => Sonar::KIND,
            AnyMessage::PoseEstimate(_) => PoseEstimate::KIND,
            AnyMessage::SubmapChunk(_) => SubmapChunk::KIND,
            AnyMessage::Status(_) => Status::KIND,
            AnyMessage::Command(_) => Command::KIND,
            AnyMessage::LinkQuality(_) => LinkQuality::KIND,
            AnyMessage::ObjectOfInterest(_) => ObjectOfInterest::KIND,
            AnyMessage::RelayTelemetry(_) => RelayTelemetry::KIND,
            AnyMessage::GlobalMapSummary(_) => GlobalMapSummary::KIND,
            AnyMessage::GlobalMapTile(_) => GlobalMapTile::KIND,
            AnyMessage::MapMark(_) => MapMark::KIND,
            AnyMessage::SensorFrame(_) => SensorFrame::KIND,
            AnyMessage::MotionRequest(_) => MotionRequest::KIND,
            AnyMessage::SubmapIndex(_) => SubmapIndex::KIND,
            AnyMessage::SubmapRequest(_) => SubmapRequest::KIND,
            AnyMessage::ConstraintDecision(_) => ConstraintDecision::KIND,
            AnyMessage::ConstraintList(_) => ConstraintList::KIND,
            AnyMessage::FrontierAssignment(_) => FrontierAssignment::KIND,
            AnyMessage::LandmarkMap(_) => LandmarkMap::KIND,
        }
    }
}

/// Decodes an envelope of whatever kind its header says, with all of [`decode`]'s checks.
pub fn decode_any(bytes: &[u8]) -> Result<(Header, AnyMessage), WireError> {
    fn get<P: Message>(
        bytes: &[u8],
        wrap: fn(P) -> AnyMessage,
    ) -> Result<(Header, AnyMessage), WireError> {
        let env = decode::<P>(bytes)?;
        Ok((env.header(), wrap(env.payload)))
    }
    match peek_header(bytes)?.kind {
        MessageKind::LaserScan => get(bytes, AnyMessage::LaserScan),
        MessageKind::Odometry => get(bytes, AnyMessage::Odometry),
        MessageKind::Gyro => get(bytes, AnyMessage::Gyro),
        MessageKind::Sonar => get(bytes, AnyMessage::Sonar),
        MessageKind::PoseEstimate => get(bytes, AnyMessage::PoseEstimate),
        MessageKind::SubmapChunk => get(bytes, AnyMessage::SubmapChunk),
        MessageKind::Status => get(bytes, AnyMessage::Status),
        MessageKind::Command => get(bytes, AnyMessage::Command),
        MessageKind::LinkQuality => get(bytes, AnyMessage::LinkQuality),
        MessageKind::ObjectOfInterest => get(bytes, AnyMessage::ObjectOfInterest),
        MessageKind::RelayTelemetry => get(bytes, AnyMessage::RelayTelemetry),
        MessageKind::GlobalMapSummary => get(bytes, AnyMessage::GlobalMapSummary),
        MessageKind::GlobalMapTile => get(bytes, AnyMessage::GlobalMapTile),
        MessageKind::MapMark => get(bytes, AnyMessage::MapMark),
        MessageKind::SensorFrame => get(bytes, AnyMessage::SensorFrame),
        MessageKind::MotionRequest => get(bytes, AnyMessage::MotionRequest),
        MessageKind::SubmapIndex => get(bytes, AnyMessage::SubmapIndex),
        MessageKind::SubmapRequest => get(bytes, AnyMessage::SubmapRequest),
        MessageKind::ConstraintDecision => get(bytes, AnyMessage::ConstraintDecision),
        MessageKind::ConstraintList => get(bytes, AnyMessage::ConstraintList),
        MessageKind::FrontierAssignment => get(bytes, AnyMessage::FrontierAssignment),
        MessageKind::LandmarkMap => get(bytes, AnyMessage::LandmarkMap),
    }
}
