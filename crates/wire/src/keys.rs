//! Every Zenoh key expression of meshslam, built and parsed here and nowhere else.
//!
//! | key | payload |
//! |-----|---------|
//! | `meshslam/<mission>/robot/<id>/scan` | [`LaserScan`](crate::LaserScan) |
//! | `meshslam/<mission>/robot/<id>/odom` | [`Odometry`](crate::Odometry) |
//! | `meshslam/<mission>/robot/<id>/gyro` | [`Gyro`](crate::Gyro) |
//! | `meshslam/<mission>/robot/<id>/sonar` | [`Sonar`](crate::Sonar) |
//! | `meshslam/<mission>/robot/<id>/pose` | [`PoseEstimate`](crate::PoseEstimate) |
//! | `meshslam/<mission>/robot/<id>/status` | [`Status`](crate::Status) |
//! | `meshslam/<mission>/robot/<id>/cmd` | [`Command`](crate::Command) |
//! | `meshslam/<mission>/robot/<id>/submap/<seq>` | [`SubmapChunk`](crate::SubmapChunk) |
//! | `meshslam/<mission>/robot/<id>/landmarks` | [`LandmarkMap`](crate::LandmarkMap) (robot to robots) |
//! | `meshslam/<mission>/map/global` | [`GlobalMapSummary`](crate::GlobalMapSummary) |
//! | `meshslam/<mission>/map/global/tile/<tx>/<ty>` | [`GlobalMapTile`](crate::GlobalMapTile) (signed tile indices) |
//! | `meshslam/<mission>/map/constraints` | [`ConstraintList`](crate::ConstraintList) (master to all) |
//! | `meshslam/<mission>/map/assignment` | [`FrontierAssignment`](crate::FrontierAssignment) (master to robots) |
//! | `meshslam/<mission>/map/decision` | [`ConstraintDecision`](crate::ConstraintDecision) (console to master) |
//! | `meshslam/<mission>/repl/<id>/index` | [`SubmapIndex`](crate::SubmapIndex) (what robot `<id>` holds) |
//! | `meshslam/<mission>/repl/<id>/request` | [`SubmapRequest`](crate::SubmapRequest) (asks robot `<id>`) |
//! | `meshslam/<mission>/mark/<id>` | [`MapMark`](crate::MapMark) (console only) |
//! | `meshslam/<mission>/bus/robot/<id>/sensors` | [`SensorFrame`](crate::SensorFrame) (sensor bus, never impaired) |
//! | `meshslam/<mission>/bus/robot/<id>/motion` | [`MotionRequest`](crate::MotionRequest) (sensor bus) |
//! | `meshslam/<mission>/link/<a>/<b>` | [`LinkQuality`](crate::LinkQuality), `a`/`b` as `robot-3`, `relay-1`, ... |
//! | `meshslam/<mission>/relay/<id>/telemetry` | [`RelayTelemetry`](crate::RelayTelemetry) |
//! | `meshslam/<mission>/ooi/<robot>/<id>` | [`ObjectOfInterest`](crate::ObjectOfInterest) |
//! | `meshslam/<mission>/alive/<role>/<id>` | liveliness token (no payload) |
//!
//! Numbers are canonical decimal. Every chunk is plain (the mission is `[A-Za-z0-9_-]+`),
//! so every key built here is a valid Zenoh key expression; wildcards appear only in the
//! subscription builders.

use std::fmt;
use std::str::FromStr;

use crate::envelope::MessageKind;
use crate::error::WireError;
use crate::ids::{MissionId, NodeId, RobotId, Role, parse_index};

/// First chunk of every meshslam key.
pub const ROOT: &str = "meshslam";

/// The per-robot streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    Scan,
    Odom,
    Gyro,
    Sonar,
    Pose,
    Status,
    Cmd,
}

impl Topic {
    pub const ALL: [Topic; 7] = [
        Topic::Scan,
        Topic::Odom,
        Topic::Gyro,
        Topic::Sonar,
        Topic::Pose,
        Topic::Status,
        Topic::Cmd,
    ];

    pub const fn as_str(self) -> &'static str {
        match self {
            Topic::Scan => "scan",
            Topic::Odom => "odom",
            Topic::Gyro => "gyro",
            Topic::Sonar => "sonar",
            Topic::Pose => "pose",
            Topic::Status => "status",
            Topic::Cmd => "cmd",
        }
    }

    /// The message kind published on this topic.
    pub const fn kind(self) -> MessageKind {
        match self {
            Topic::Scan => MessageKind::LaserScan,
            Topic::Odom => MessageKind::Odometry,
            Topic::Gyro => MessageKind::Gyro,
            Topic::Sonar => MessageKind::Sonar,
            Topic::Pose => MessageKind::PoseEstimate,
            Topic::Status => MessageKind::Status,
            Topic::Cmd => MessageKind::Command,
        }
    }
}

impl fmt::Display for Topic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Topic {
    type Err = WireError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Topic::ALL
            .into_iter()
            .find(|t| t.as_str() == s)
            .ok_or_else(|| WireError::InvalidKey {
                key: s.to_owned(),
                reason: "not a robot topic".to_owned(),
            })
    }
}

/// `meshslam/<mission>/robot/<id>/<topic>`
pub fn robot(mission: &MissionId, robot: RobotId, topic: Topic) -> String {
    format!("{ROOT}/{mission}/robot/{robot}/{topic}")
}

/// `meshslam/<mission>/robot/*/<topic>`: one topic of every robot.
pub fn all_robots(mission: &MissionId, topic: Topic) -> String {
    format!("{ROOT}/{mission}/robot/*/{topic}")
}

/// `meshslam/<mission>/robot/<id>/**`: everything one robot publishes (and its commands).
pub fn robot_all(mission: &MissionId, robot: RobotId) -> String {
    format!("{ROOT}/{mission}/robot/{robot}/**")
}

/// `meshslam/<mission>/robot/<id>/submap/<seq>`
pub fn submap(mission: &MissionId, robot: RobotId, seq: u32) -> String {
    format!("{ROOT}/{mission}/robot/{robot}/submap/{seq}")
}

/// `meshslam/<mission>/robot/<id>/submap/*`: every sub-map of one robot.
pub fn submaps_of(mission: &MissionId, robot: RobotId) -> String {
    format!("{ROOT}/{mission}/robot/{robot}/submap/*")
}

/// `meshslam/<mission>/robot/*/submap/*`: every sub-map of every robot.
pub fn all_submaps(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/robot/*/submap/*")
}

/// `meshslam/<mission>/robot/<id>/landmarks`: one robot's own landmark map.
pub fn landmark_map(mission: &MissionId, robot: RobotId) -> String {
    format!("{ROOT}/{mission}/robot/{robot}/landmarks")
}

/// `meshslam/<mission>/robot/*/landmarks`: every robot's landmark map.
pub fn all_landmark_maps(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/robot/*/landmarks")
}

/// `meshslam/<mission>/map/global`
pub fn global_map(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/map/global")
}

/// `meshslam/<mission>/map/global/tile/<tx>/<ty>`
pub fn global_map_tile(mission: &MissionId, tx: i32, ty: i32) -> String {
    format!("{ROOT}/{mission}/map/global/tile/{tx}/{ty}")
}

/// `meshslam/<mission>/map/global/tile/*/*`: every tile of the global map.
pub fn global_map_tiles(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/map/global/tile/*/*")
}

/// `meshslam/<mission>/map/global/**`: the summary and every tile.
pub fn global_map_all(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/map/global/**")
}

/// `meshslam/<mission>/map/constraints`: the master's inter-robot constraint list.
pub fn constraint_list(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/map/constraints")
}

/// `meshslam/<mission>/map/assignment`: the master's frontier assignment.
pub fn frontier_assignment(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/map/assignment")
}

/// `meshslam/<mission>/map/decision`: the operator's constraint decisions.
pub fn constraint_decision(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/map/decision")
}

/// `meshslam/<mission>/repl/<id>/index`: the sub-map index robot `<id>` gossips.
pub fn submap_index(mission: &MissionId, robot: RobotId) -> String {
    format!("{ROOT}/{mission}/repl/{robot}/index")
}

/// `meshslam/<mission>/repl/*/index`: every robot's sub-map index.
pub fn all_submap_indexes(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/repl/*/index")
}

/// `meshslam/<mission>/repl/<id>/request`: sub-map requests robot `<id>` serves.
pub fn submap_request(mission: &MissionId, robot: RobotId) -> String {
    format!("{ROOT}/{mission}/repl/{robot}/request")
}

/// `meshslam/<mission>/mark/<id>`
pub fn mark(mission: &MissionId, id: u32) -> String {
    format!("{ROOT}/{mission}/mark/{id}")
}

/// `meshslam/<mission>/mark/*`
pub fn all_marks(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/mark/*")
}

/// `meshslam/<mission>/bus/robot/<id>/sensors`: the simulator's readings for one robot.
pub fn bus_sensors(mission: &MissionId, robot: RobotId) -> String {
    format!("{ROOT}/{mission}/bus/robot/{robot}/sensors")
}

/// `meshslam/<mission>/bus/robot/<id>/motion`: one robot's wheel command to the simulator.
pub fn bus_motion(mission: &MissionId, robot: RobotId) -> String {
    format!("{ROOT}/{mission}/bus/robot/{robot}/motion")
}

/// `meshslam/<mission>/bus/robot/*/motion`: every robot's wheel command.
pub fn bus_all_motion(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/bus/robot/*/motion")
}

/// `meshslam/<mission>/link/<a>/<b>`
pub fn link(mission: &MissionId, a: NodeId, b: NodeId) -> String {
    format!("{ROOT}/{mission}/link/{a}/{b}")
}

/// `meshslam/<mission>/link/*/*`
pub fn all_links(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/link/*/*")
}

/// `meshslam/<mission>/relay/<id>/telemetry`
pub fn relay_telemetry(mission: &MissionId, relay: u16) -> String {
    format!("{ROOT}/{mission}/relay/{relay}/telemetry")
}

/// `meshslam/<mission>/relay/*/telemetry`
pub fn all_relay_telemetry(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/relay/*/telemetry")
}

/// `meshslam/<mission>/ooi/<robot>/<id>`
pub fn ooi(mission: &MissionId, robot: RobotId, id: u32) -> String {
    format!("{ROOT}/{mission}/ooi/{robot}/{id}")
}

/// `meshslam/<mission>/ooi/*/*`
pub fn all_ooi(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/ooi/*/*")
}

/// Liveliness token `meshslam/<mission>/alive/<role>/<id>` (the simulator's id is 0).
pub fn alive(mission: &MissionId, node: NodeId) -> String {
    format!("{ROOT}/{mission}/alive/{}/{}", node.role(), node.index())
}

/// `meshslam/<mission>/alive/**`: every liveliness token of the mission.
pub fn alive_all(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/alive/**")
}

/// `meshslam/<mission>/alive/<role>/*`
pub fn alive_role(mission: &MissionId, role: Role) -> String {
    format!("{ROOT}/{mission}/alive/{role}/*")
}

/// `meshslam/<mission>/**`: everything of the mission (recorders, the console).
pub fn mission_all(mission: &MissionId) -> String {
    format!("{ROOT}/{mission}/**")
}

/// Key patterns of the secure mesh's access-control rules (`relay/src/mesh/acl.rs`). The
/// mission chunk is `*`: a certificate belongs to one mission's CA, and a node's mesh
/// settings do not know the mission.
pub mod acl {
    use super::{NodeId, ROOT, RobotId, Role};

    /// `meshslam/**`: everything of every mission.
    pub fn everything() -> String {
        format!("{ROOT}/**")
    }

    /// `meshslam/*/robot/<id>/**`: one robot's streams (including its command key).
    pub fn robot_streams(robot: RobotId) -> String {
        format!("{ROOT}/*/robot/{robot}/**")
    }

    /// `meshslam/*/robot/*/cmd`: every command key.
    pub fn commands() -> String {
        format!("{ROOT}/*/robot/*/cmd")
    }

    /// `meshslam/*/ooi/<robot>/*`: the objects of interest one robot reports.
    pub fn objects_of(robot: RobotId) -> String {
        format!("{ROOT}/*/ooi/{robot}/*")
    }

    /// `meshslam/*/link/<node>/*`: the links one node reports.
    pub fn links_from(node: NodeId) -> String {
        format!("{ROOT}/*/link/{node}/*")
    }

    /// `meshslam/*/alive/<role>/<id>`: one node's liveliness token.
    pub fn alive(node: NodeId) -> String {
        format!("{ROOT}/*/alive/{}/{}", node.role(), node.index())
    }

    /// `meshslam/*/alive/<role>/*`: the liveliness tokens of one role.
    pub fn alive_role(role: Role) -> String {
        format!("{ROOT}/*/alive/{role}/*")
    }

    /// `meshslam/*/map/global/**`: the master's global map summary and tiles (any robot
    /// may be master).
    pub fn global_map() -> String {
        format!("{ROOT}/*/map/global/**")
    }

    /// `meshslam/*/map/assignment`: the master's frontier assignment (any robot may be
    /// master).
    pub fn frontier_assignments() -> String {
        format!("{ROOT}/*/map/assignment")
    }

    /// `meshslam/*/repl/<id>/index`: the sub-map index one robot gossips.
    pub fn submap_index_of(robot: RobotId) -> String {
        format!("{ROOT}/*/repl/{robot}/index")
    }

    /// `meshslam/*/repl/*/request`: sub-map requests (any robot may ask any other).
    pub fn submap_requests() -> String {
        format!("{ROOT}/*/repl/*/request")
    }

    /// `meshslam/*/map/constraints`: the master's constraint list (robots only: any robot
    /// may be master).
    pub fn constraint_lists() -> String {
        format!("{ROOT}/*/map/constraints")
    }

    /// `meshslam/*/map/decision`: the operator's constraint decisions (consoles only).
    pub fn constraint_decisions() -> String {
        format!("{ROOT}/*/map/decision")
    }

    /// `meshslam/*/mark/*`: the operator's map marks (only consoles may put there).
    pub fn map_marks() -> String {
        format!("{ROOT}/*/mark/*")
    }
}

/// A concrete (wildcard-free) meshslam key, parsed.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ParsedKey {
    Robot {
        mission: MissionId,
        robot: RobotId,
        topic: Topic,
    },
    Submap {
        mission: MissionId,
        robot: RobotId,
        seq: u32,
    },
    LandmarkMap {
        mission: MissionId,
        robot: RobotId,
    },
    GlobalMap {
        mission: MissionId,
    },
    GlobalMapTile {
        mission: MissionId,
        tx: i32,
        ty: i32,
    },
    Mark {
        mission: MissionId,
        id: u32,
    },
    ConstraintDecision {
        mission: MissionId,
    },
    ConstraintList {
        mission: MissionId,
    },
    FrontierAssignment {
        mission: MissionId,
    },
    SubmapIndex {
        mission: MissionId,
        robot: RobotId,
    },
    SubmapRequest {
        mission: MissionId,
        robot: RobotId,
    },
    BusSensors {
        mission: MissionId,
        robot: RobotId,
    },
    BusMotion {
        mission: MissionId,
        robot: RobotId,
    },
    Link {
        mission: MissionId,
        a: NodeId,
        b: NodeId,
    },
    RelayTelemetry {
        mission: MissionId,
        relay: u16,
    },
    Ooi {
        mission: MissionId,
        robot: RobotId,
        id: u32,
    },
    Alive {
        mission: MissionId,
        node: NodeId,
    },
}

impl ParsedKey {
    pub fn mission(&self) -> &MissionId {
        match self {
            ParsedKey::Robot { mission, .. }
            | ParsedKey::Submap { mission, .. }
            | ParsedKey::LandmarkMap { mission, .. }
            | ParsedKey::GlobalMap { mission }
            | ParsedKey::GlobalMapTile { mission, .. }
            | ParsedKey::Mark { mission, .. }
            | ParsedKey::ConstraintDecision { mission }
            | ParsedKey::ConstraintList { mission }
            | ParsedKey::FrontierAssignment { mission }
            | ParsedKey::SubmapIndex { mission, .. }
            | ParsedKey::SubmapRequest { mission, .. }
            | ParsedKey::BusSensors { mission, .. }
            | ParsedKey::BusMotion { mission, .. }
            | ParsedKey::Link { mission, .. }
            | ParsedKey::RelayTelemetry { mission, .. }
            | ParsedKey::Ooi { mission, .. }
            | ParsedKey::Alive { mission, .. } => mission,
        }
    }

    /// The message kind that travels on this key (`None` for liveliness tokens, which
    /// carry none). Receivers check it against the envelope's header.
    pub fn kind(&self) -> Option<MessageKind> {
        match self {
            ParsedKey::Robot { topic, .. } => Some(topic.kind()),
            ParsedKey::Submap { .. } => Some(MessageKind::SubmapChunk),
            ParsedKey::LandmarkMap { .. } => Some(MessageKind::LandmarkMap),
            ParsedKey::Link { .. } => Some(MessageKind::LinkQuality),
            ParsedKey::RelayTelemetry { .. } => Some(MessageKind::RelayTelemetry),
            ParsedKey::Ooi { .. } => Some(MessageKind::ObjectOfInterest),
            ParsedKey::GlobalMap { .. } => Some(MessageKind::GlobalMapSummary),
            ParsedKey::GlobalMapTile { .. } => Some(MessageKind::GlobalMapTile),
            ParsedKey::Mark { .. } => Some(MessageKind::MapMark),
            ParsedKey::ConstraintDecision { .. } => Some(MessageKind::ConstraintDecision),
            ParsedKey::ConstraintList { .. } => Some(MessageKind::ConstraintList),
            ParsedKey::FrontierAssignment { .. } => Some(MessageKind::FrontierAssignment),
            ParsedKey::SubmapIndex { .. } => Some(MessageKind::SubmapIndex),
            ParsedKey::SubmapRequest { .. } => Some(MessageKind::SubmapRequest),
            ParsedKey::BusSensors { .. } => Some(MessageKind::SensorFrame),
            ParsedKey::BusMotion { .. } => Some(MessageKind::MotionRequest),
            ParsedKey::Alive { .. } => None,
        }
    }

    /// The key this was parsed from (`parse(k)?.to_key() == k`).
    pub fn to_key(&self) -> String {
        match self {
            ParsedKey::Robot {
                mission,
                robot: r,
                topic,
            } => robot(mission, *r, *topic),
            ParsedKey::Submap {
                mission,
                robot,
                seq,
            } => submap(mission, *robot, *seq),
            ParsedKey::LandmarkMap { mission, robot } => landmark_map(mission, *robot),
            ParsedKey::GlobalMap { mission } => global_map(mission),
            ParsedKey::GlobalMapTile { mission, tx, ty } => global_map_tile(mission, *tx, *ty),
            ParsedKey::Mark { mission, id } => mark(mission, *id),
            ParsedKey::ConstraintDecision { mission } => constraint_decision(mission),
            ParsedKey::ConstraintList { mission } => constraint_list(mission),
            ParsedKey::FrontierAssignment { mission } => frontier_assignment(mission),
            ParsedKey::SubmapIndex { mission, robot } => submap_index(mission, *robot),
            ParsedKey::SubmapRequest { mission, robot } => submap_request(mission, *robot),
            ParsedKey::BusSensors { mission, robot } => bus_sensors(mission, *robot),
            ParsedKey::BusMotion { mission, robot } => bus_motion(mission, *robot),
            ParsedKey::Link { mission, a, b } => link(mission, *a, *b),
            ParsedKey::RelayTelemetry { mission, relay } => relay_telemetry(mission, *relay),
            ParsedKey::Ooi { mission, robot, id } => ooi(mission, *robot, *id),
            ParsedKey::Alive { mission, node } => alive(mission, *node),
        }
    }
}

/// Parses any concrete meshslam key (as a sample's key expression arrives).
pub fn parse(key: &str) -> Result<ParsedKey, WireError> {
    let bad = |reason: &str| WireError::InvalidKey {
        key: key.to_owned(),
        reason: reason.to_owned(),
    };
    let in_key = |e: WireError| match e {
        WireError::InvalidKey { reason, .. } => WireError::InvalidKey {
            key: key.to_owned(),
            reason,
        },
        WireError::InvalidMission { reason, .. } => WireError::InvalidKey {
            key: key.to_owned(),
            reason: format!("mission: {reason}"),
        },
        other => other,
    };
    let parts: Vec<&str> = key.split('/').collect();
    let (root, mission, rest) = match parts.as_slice() {
        [root, mission, rest @ ..] => (*root, *mission, rest),
        _ => return Err(bad("too few chunks")),
    };
    if root != ROOT {
        return Err(bad("does not start with `meshslam/`"));
    }
    let mission = MissionId::new(mission).map_err(in_key)?;
    let parsed = match rest {
        ["robot", id, "submap", seq] => ParsedKey::Submap {
            mission,
            robot: id.parse().map_err(in_key)?,
            seq: parse_index(seq, "sub-map seq").map_err(in_key)?,
        },
        ["robot", id, "landmarks"] => ParsedKey::LandmarkMap {
            mission,
            robot: id.parse().map_err(in_key)?,
        },
        ["robot", id, topic] => ParsedKey::Robot {
            mission,
            robot: id.parse().map_err(in_key)?,
            topic: topic.parse().map_err(in_key)?,
        },
        ["map", "global"] => ParsedKey::GlobalMap { mission },
        ["map", "global", "tile", tx, ty] => ParsedKey::GlobalMapTile {
            mission,
            tx: parse_signed(tx, "tile column").map_err(in_key)?,
            ty: parse_signed(ty, "tile row").map_err(in_key)?,
        },
        ["map", "decision"] => ParsedKey::ConstraintDecision { mission },
        ["map", "constraints"] => ParsedKey::ConstraintList { mission },
        ["map", "assignment"] => ParsedKey::FrontierAssignment { mission },
        ["repl", id, "index"] => ParsedKey::SubmapIndex {
            mission,
            robot: id.parse().map_err(in_key)?,
        },
        ["repl", id, "request"] => ParsedKey::SubmapRequest {
            mission,
            robot: id.parse().map_err(in_key)?,
        },
        ["mark", id] => ParsedKey::Mark {
            mission,
            id: parse_index(id, "mark id").map_err(in_key)?,
        },
        ["bus", "robot", id, "sensors"] => ParsedKey::BusSensors {
            mission,
            robot: id.parse().map_err(in_key)?,
        },
        ["bus", "robot", id, "motion"] => ParsedKey::BusMotion {
            mission,
            robot: id.parse().map_err(in_key)?,
        },
        ["link", a, b] => {
            let a: NodeId = a.parse().map_err(in_key)?;
            let b: NodeId = b.parse().map_err(in_key)?;
            ParsedKey::Link { mission, a, b }
        }
        ["relay", id, "telemetry"] => ParsedKey::RelayTelemetry {
            mission,
            relay: parse_index(id, "relay id").map_err(in_key)?,
        },
        ["ooi", robot, id] => ParsedKey::Ooi {
            mission,
            robot: robot.parse().map_err(in_key)?,
            id: parse_index(id, "ooi id").map_err(in_key)?,
        },
        ["alive", role, id] => {
            let role: Role = role.parse().map_err(in_key)?;
            let index = parse_index(id, "node id").map_err(in_key)?;
            ParsedKey::Alive {
                mission,
                node: NodeId::from_role(role, index).map_err(in_key)?,
            }
        }
        _ => return Err(bad("not a meshslam key shape")),
    };
    Ok(parsed)
}

/// A canonical signed decimal (`-3`, `0`, `12`; not `-0`, `+1` or `007`).
fn parse_signed(s: &str, what: &'static str) -> Result<i32, WireError> {
    let (negative, digits) = match s.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, s),
    };
    let magnitude: u32 = parse_index(digits, what)?;
    let bad = || WireError::InvalidKey {
        key: s.to_owned(),
        reason: format!("{what} must be a canonical signed decimal number"),
    };
    if negative {
        if magnitude == 0 {
            return Err(bad());
        }
        0i32.checked_sub_unsigned(magnitude).ok_or_else(bad)
    } else {
        i32::try_from(magnitude).map_err(|_| bad())
    }
}

/// Parses a liveliness key into its mission and node.
pub fn parse_alive(key: &str) -> Result<(MissionId, NodeId), WireError> {
    match parse(key)? {
        ParsedKey::Alive { mission, node } => Ok((mission, node)),
        _ => Err(WireError::InvalidKey {
            key: key.to_owned(),
            reason: "not a liveliness key (meshslam/<mission>/alive/<role>/<id>)".to_owned(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m() -> MissionId {
        MissionId::new("site-7").unwrap()
    }

    #[test]
    fn builders_make_the_documented_keys() {
        let m = m();
        let r = RobotId(3);
        assert_eq!(robot(&m, r, Topic::Scan), "meshslam/site-7/robot/3/scan");
        assert_eq!(robot(&m, r, Topic::Cmd), "meshslam/site-7/robot/3/cmd");
        assert_eq!(all_robots(&m, Topic::Pose), "meshslam/site-7/robot/*/pose");
        assert_eq!(robot_all(&m, r), "meshslam/site-7/robot/3/**");
        assert_eq!(submap(&m, r, 12), "meshslam/site-7/robot/3/submap/12");
        assert_eq!(submaps_of(&m, r), "meshslam/site-7/robot/3/submap/*");
        assert_eq!(all_submaps(&m), "meshslam/site-7/robot/*/submap/*");
        assert_eq!(landmark_map(&m, r), "meshslam/site-7/robot/3/landmarks");
        assert_eq!(all_landmark_maps(&m), "meshslam/site-7/robot/*/landmarks");
        assert_eq!(
            parse("meshslam/site-7/robot/3/landmarks").unwrap().kind(),
            Some(MessageKind::LandmarkMap)
        );
        assert_eq!(global_map(&m), "meshslam/site-7/map/global");
        assert_eq!(
            global_map_tile(&m, -3, 12),
            "meshslam/site-7/map/global/tile/-3/12"
        );
        assert_eq!(global_map_tiles(&m), "meshslam/site-7/map/global/tile/*/*");
        assert_eq!(global_map_all(&m), "meshslam/site-7/map/global/**");
        assert_eq!(mark(&m, 4), "meshslam/site-7/mark/4");
        assert_eq!(all_marks(&m), "meshslam/site-7/mark/*");
        assert_eq!(constraint_decision(&m), "meshslam/site-7/map/decision");
        assert_eq!(constraint_list(&m), "meshslam/site-7/map/constraints");
        assert_eq!(frontier_assignment(&m), "meshslam/site-7/map/assignment");
        assert_eq!(submap_index(&m, r), "meshslam/site-7/repl/3/index");
        assert_eq!(all_submap_indexes(&m), "meshslam/site-7/repl/*/index");
        assert_eq!(submap_request(&m, r), "meshslam/site-7/repl/3/request");
        assert_eq!(bus_sensors(&m, r), "meshslam/site-7/bus/robot/3/sensors");
        assert_eq!(bus_motion(&m, r), "meshslam/site-7/bus/robot/3/motion");
        assert_eq!(bus_all_motion(&m), "meshslam/site-7/bus/robot/*/motion");
        assert_eq!(
            link(&m, NodeId::Robot(r), NodeId::Relay(1)),
            "meshslam/site-7/link/robot-3/relay-1"
        );
        assert_eq!(all_links(&m), "meshslam/site-7/link/*/*");
        assert_eq!(relay_telemetry(&m, 2), "meshslam/site-7/relay/2/telemetry");
        assert_eq!(all_relay_telemetry(&m), "meshslam/site-7/relay/*/telemetry");
        assert_eq!(ooi(&m, r, 9), "meshslam/site-7/ooi/3/9");
        assert_eq!(all_ooi(&m), "meshslam/site-7/ooi/*/*");
        assert_eq!(alive(&m, NodeId::Robot(r)), "meshslam/site-7/alive/robot/3");
        assert_eq!(
            alive(&m, NodeId::Simulator),
            "meshslam/site-7/alive/simulator/0"
        );
        assert_eq!(alive_all(&m), "meshslam/site-7/alive/**");
        assert_eq!(alive_role(&m, Role::Relay), "meshslam/site-7/alive/relay/*");
        assert_eq!(mission_all(&m), "meshslam/site-7/**");
    }

    #[test]
    fn acl_patterns() {
        let r = RobotId(3);
        assert_eq!(acl::everything(), "meshslam/**");
        assert_eq!(acl::robot_streams(r), "meshslam/*/robot/3/**");
        assert_eq!(acl::commands(), "meshslam/*/robot/*/cmd");
        assert_eq!(acl::objects_of(r), "meshslam/*/ooi/3/*");
        assert_eq!(
            acl::links_from(NodeId::Robot(r)),
            "meshslam/*/link/robot-3/*"
        );
        assert_eq!(acl::alive(NodeId::Relay(2)), "meshslam/*/alive/relay/2");
        assert_eq!(acl::alive_role(Role::Console), "meshslam/*/alive/console/*");
        assert_eq!(acl::global_map(), "meshslam/*/map/global/**");
        assert_eq!(acl::map_marks(), "meshslam/*/mark/*");
        assert_eq!(acl::submap_index_of(RobotId(3)), "meshslam/*/repl/3/index");
        assert_eq!(acl::submap_requests(), "meshslam/*/repl/*/request");
        assert_eq!(acl::constraint_decisions(), "meshslam/*/map/decision");
        assert_eq!(acl::constraint_lists(), "meshslam/*/map/constraints");
        assert_eq!(acl::frontier_assignments(), "meshslam/*/map/assignment");
    }

    #[test]
    fn every_concrete_key_parses_back() {
        let m = m();
        let mut keys: Vec<ParsedKey> = Topic::ALL
            .into_iter()
            .map(|topic| ParsedKey::Robot {
                mission: m.clone(),
                robot: RobotId(65535),
                topic,
            })
            .collect();
        keys.extend([
            ParsedKey::Submap {
                mission: m.clone(),
                robot: RobotId(0),
                seq: u32::MAX,
            },
            ParsedKey::GlobalMap { mission: m.clone() },
            ParsedKey::GlobalMapTile {
                mission: m.clone(),
                tx: i32::MIN,
                ty: i32::MAX,
            },
            ParsedKey::GlobalMapTile {
                mission: m.clone(),
                tx: 0,
                ty: -1,
            },
            ParsedKey::Mark {
                mission: m.clone(),
                id: 7,
            },
            ParsedKey::ConstraintDecision { mission: m.clone() },
            ParsedKey::LandmarkMap {
                mission: m.clone(),
                robot: RobotId(4),
            },
            ParsedKey::ConstraintList { mission: m.clone() },
            ParsedKey::FrontierAssignment { mission: m.clone() },
            ParsedKey::SubmapIndex {
                mission: m.clone(),
                robot: RobotId(4),
            },
            ParsedKey::SubmapRequest {
                mission: m.clone(),
                robot: RobotId(65535),
            },
            ParsedKey::BusSensors {
                mission: m.clone(),
                robot: RobotId(1),
            },
            ParsedKey::BusMotion {
                mission: m.clone(),
                robot: RobotId(1),
            },
            ParsedKey::Link {
                mission: m.clone(),
                a: NodeId::Simulator,
                b: NodeId::Console(4),
            },
            ParsedKey::RelayTelemetry {
                mission: m.clone(),
                relay: 10,
            },
            ParsedKey::Ooi {
                mission: m.clone(),
                robot: RobotId(2),
                id: 100,
            },
        ]);
        for node in [
            NodeId::Robot(RobotId(1)),
            NodeId::Relay(2),
            NodeId::Console(3),
            NodeId::Simulator,
        ] {
            keys.push(ParsedKey::Alive {
                mission: m.clone(),
                node,
            });
        }
        for parsed in keys {
            let key = parsed.to_key();
            assert_eq!(parse(&key).unwrap(), parsed, "{key}");
            assert_eq!(parse(&key).unwrap().mission(), &m);
        }
        assert_eq!(
            parse("meshslam/site-7/robot/2/cmd").unwrap().kind(),
            Some(MessageKind::Command)
        );
        assert_eq!(
            parse("meshslam/site-7/robot/2/submap/0").unwrap().kind(),
            Some(MessageKind::SubmapChunk)
        );
        assert_eq!(
            parse("meshslam/site-7/repl/2/request").unwrap().kind(),
            Some(MessageKind::SubmapRequest)
        );
        assert_eq!(
            parse("meshslam/site-7/map/assignment").unwrap().kind(),
            Some(MessageKind::FrontierAssignment)
        );
        assert_eq!(parse("meshslam/site-7/alive/robot/2").unwrap().kind(), None);
        assert_eq!(
            parse_alive("meshslam/site-7/alive/relay/5").unwrap(),
            (m.clone(), NodeId::Relay(5))
        );
        assert!(parse_alive("meshslam/site-7/robot/5/pose").is_err());
    }

    #[test]
    fn bad_keys_are_rejected_with_the_key_named() {
        for bad in [
            "",
            "meshslam",
            "meshslam/site-7",
            "other/site-7/robot/3/scan",
            "meshslam/site 7/robot/3/scan",
            "meshslam/site-7/robot/3/lidar",
            "meshslam/site-7/robot/03/scan",
            "meshslam/site-7/robot/*/scan",
            "meshslam/site-7/robot/65536/scan",
            "meshslam/site-7/robot/3/scan/extra",
            "meshslam/site-7/robot/3/submap/-1",
            "meshslam/site-7/robot/3/submap",
            "meshslam/site-7/map/local",
            "meshslam/site-7/map/global/tile/-0/1",
            "meshslam/site-7/map/global/tile/+1/1",
            "meshslam/site-7/map/global/tile/01/1",
            "meshslam/site-7/map/global/tile/2147483648/1",
            "meshslam/site-7/map/global/tile/1",
            "meshslam/site-7/mark/x",
            "meshslam/site-7/map/decision/1",
            "meshslam/site-7/map/constraints/1",
            "meshslam/site-7/map/assignment/3",
            "meshslam/site-7/repl/3/offer",
            "meshslam/site-7/repl/x/index",
            "meshslam/site-7/repl/3",
            "meshslam/site-7/bus/robot/1/lidar",
            "meshslam/site-7/link/robot-3",
            "meshslam/site-7/link/robot-3/bogus-1",
            "meshslam/site-7/alive/simulator/1",
            "meshslam/site-7/alive/ghost/1",
            "meshslam/site-7/alive/**",
            "meshslam/site-7/relay/x/telemetry",
            "meshslam//robot/3/scan",
        ] {
            match parse(bad) {
                Err(WireError::InvalidKey { key, .. }) => assert_eq!(key, bad),
                other => panic!("{bad:?} gave {other:?}"),
            }
        }
    }
}
