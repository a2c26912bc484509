//! Identities of the nodes on the mesh and of the mission.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize};

use crate::error::WireError;

/// A robot's number, unique within a mission. Displays as the bare number (`3`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct RobotId(pub u16);

impl fmt::Display for RobotId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl FromStr for RobotId {
    type Err = WireError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        parse_index(s, "robot id").map(RobotId)
    }
}

/// The kind of node, as used in liveliness keys (`alive/<role>/<id>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Role {
    Robot,
    Relay,
    Console,
    Simulator,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Robot, Role::Relay, Role::Console, Role::Simulator];

    /// The key-expression chunk for this role.
    pub const fn as_str(self) -> &'static str {
        match self {
            Role::Robot => "robot",
            Role::Relay => "relay",
            Role::Console => "console",
            Role::Simulator => "simulator",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Role {
    type Err = WireError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Role::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| WireError::InvalidKey {
                key: s.to_owned(),
                reason: "not a role (robot, relay, console, simulator)".to_owned(),
            })
    }
}

/// Any node on the mesh: the sender of an envelope, an end of a link.
///
/// Postcard encodes it as a varint variant index (Robot = 0, Relay = 1, Console = 2,
/// Simulator = 3; frozen) followed by the `u16` as a varint.
/// Displays as `robot-3`, `relay-1`, `console-0`, `simulator` (the form used in link keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum NodeId {
    Robot(RobotId),
    Relay(u16),
    Console(u16),
    Simulator,
}

impl NodeId {
    pub const fn role(self) -> Role {
        match self {
            NodeId::Robot(_) => Role::Robot,
            NodeId::Relay(_) => Role::Relay,
            NodeId::Console(_) => Role::Console,
            NodeId::Simulator => Role::Simulator,
        }
    }

    /// The number within the role (the simulator is always 0).
    pub const fn index(self) -> u16 {
        match self {
            NodeId::Robot(RobotId(i)) | NodeId::Relay(i) | NodeId::Console(i) => i,
            NodeId::Simulator => 0,
        }
    }

    /// Builds a node id from a role and a number; the simulator only has number 0.
    pub fn from_role(role: Role, index: u16) -> Result<Self, WireError> {
        Ok(match role {
            Role::Robot => NodeId::Robot(RobotId(index)),
            Role::Relay => NodeId::Relay(index),
            Role::Console => NodeId::Console(index),
            Role::Simulator if index == 0 => NodeId::Simulator,
            Role::Simulator => {
                return Err(WireError::InvalidKey {
                    key: index.to_string(),
                    reason: "the simulator's id is always 0".to_owned(),
                });
            }
        })
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NodeId::Simulator => f.write_str("simulator"),
            other => write!(f, "{}-{}", other.role(), other.index()),
        }
    }
}

impl FromStr for NodeId {
    type Err = WireError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "simulator" {
            return Ok(NodeId::Simulator);
        }
        let bad = || WireError::InvalidKey {
            key: s.to_owned(),
            reason: "not a node id (robot-N, relay-N, console-N, simulator)".to_owned(),
        };
        let (role, index) = s.split_once('-').ok_or_else(bad)?;
        let role: Role = role.parse().map_err(|_| bad())?;
        if role == Role::Simulator {
            return Err(bad());
        }
        NodeId::from_role(role, parse_index(index, "node index")?)
    }
}

impl From<RobotId> for NodeId {
    fn from(r: RobotId) -> Self {
        NodeId::Robot(r)
    }
}

/// Parses a canonical decimal number as used in keys: digits only, no sign, no leading
/// zero (so every number has exactly one key).
pub(crate) fn parse_index<T: FromStr>(s: &str, what: &'static str) -> Result<T, WireError> {
    let canonical = !s.is_empty()
        && s.bytes().all(|b| b.is_ascii_digit())
        && (s.len() == 1 || !s.starts_with('0'));
    let bad = || WireError::InvalidKey {
        key: s.to_owned(),
        reason: format!("{what} must be a canonical decimal number"),
    };
    if !canonical {
        return Err(bad());
    }
    s.parse().map_err(|_| bad())
}

/// A mission name: 1 to 64 characters from `[A-Za-z0-9_-]`, so it is always one plain
/// Zenoh key chunk (no `*`, `$`, `/`, `?`, `#`).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(transparent)]
pub struct MissionId(String);

impl MissionId {
    pub const MAX_LEN: usize = 64;

    pub fn new(name: impl Into<String>) -> Result<Self, WireError> {
        let name = name.into();
        let reason = if name.is_empty() {
            Some("empty")
        } else if name.len() > Self::MAX_LEN {
            Some("longer than 64 characters")
        } else if !name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            Some("only A-Z, a-z, 0-9, '_' and '-' are allowed")
        } else {
            None
        };
        match reason {
            Some(reason) => Err(WireError::InvalidMission { name, reason }),
            None => Ok(Self(name)),
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for MissionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl FromStr for MissionId {
    type Err = WireError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        MissionId::new(s)
    }
}

impl AsRef<str> for MissionId {
    fn as_ref(&self) -> &str {
        &self.0
    }
}

impl<'de> Deserialize<'de> for MissionId {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        MissionId::new(s).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mission_names() {
        for good in ["a", "sar-2026_site-B", &"x".repeat(64)] {
            assert_eq!(MissionId::new(good).unwrap().as_str(), good);
        }
        for bad in [
            "",
            &"x".repeat(65),
            "a/b",
            "a*",
            "**",
            "a b",
            "ünï",
            "$x",
            "a?b",
            "a#",
        ] {
            assert!(
                matches!(MissionId::new(bad), Err(WireError::InvalidMission { .. })),
                "{bad:?} accepted"
            );
        }
    }

    #[test]
    fn mission_deserialize_checks_the_name() {
        let bytes = postcard::to_stdvec("bad/name").unwrap();
        assert!(postcard::from_bytes::<MissionId>(&bytes).is_err());
        let bytes = postcard::to_stdvec("good").unwrap();
        assert_eq!(
            postcard::from_bytes::<MissionId>(&bytes).unwrap().as_str(),
            "good"
        );
    }

    #[test]
    fn node_ids_display_and_parse() {
        for (node, text) in [
            (NodeId::Robot(RobotId(3)), "robot-3"),
            (NodeId::Relay(0), "relay-0"),
            (NodeId::Console(65535), "console-65535"),
            (NodeId::Simulator, "simulator"),
        ] {
            assert_eq!(node.to_string(), text);
            assert_eq!(text.parse::<NodeId>().unwrap(), node);
        }
        for bad in [
            "robot-",
            "robot-03",
            "robot-+3",
            "robot-65536",
            "simulator-0",
            "x-1",
            "3",
        ] {
            assert!(bad.parse::<NodeId>().is_err(), "{bad:?} accepted");
        }
        assert_eq!(RobotId(7).to_string(), "7");
        assert_eq!("7".parse::<RobotId>().unwrap(), RobotId(7));
        assert!("07".parse::<RobotId>().is_err());
        assert!(NodeId::from_role(Role::Simulator, 1).is_err());
    }
}
