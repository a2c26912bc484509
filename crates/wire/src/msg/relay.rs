//! A relay router's link telemetry.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::validate::max_len;

/// Most neighbours one telemetry message lists.
pub const MAX_NEIGHBOURS: usize = 128;
/// Longest Zenoh id string (a 16-byte id is 32 hex digits).
pub const MAX_ZID_CHARS: usize = 32;

/// One Zenoh transport of the relay.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Neighbour {
    /// The neighbour's Zenoh id, lowercase hex.
    pub zid: String,
    /// Whether the neighbour is a router, peer or client, as Zenoh reports it.
    pub whatami: WhatAmI,
    pub bytes_in: u64,
    pub bytes_out: u64,
    /// When the relay last received anything from it (relay's clock).
    pub last_seen_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum WhatAmI {
    Router,
    Peer,
    Client,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RelayTelemetry {
    /// The relay's own Zenoh id, lowercase hex.
    pub zid: String,
    pub uptime_ns: u64,
    pub neighbours: Vec<Neighbour>,
}

fn check_zid(field: &'static str, zid: &str) -> Result<(), WireError> {
    if zid.is_empty()
        || zid.len() > MAX_ZID_CHARS
        || !zid
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    {
        return Err(WireError::invalid(
            field,
            format!("{zid:?} is not 1..=32 lowercase hex digits"),
        ));
    }
    Ok(())
}

impl Message for RelayTelemetry {
    const KIND: MessageKind = MessageKind::RelayTelemetry;

    fn validate(&self) -> Result<(), WireError> {
        check_zid("zid", &self.zid)?;
        max_len("neighbours", self.neighbours.len(), MAX_NEIGHBOURS)?;
        for n in &self.neighbours {
            check_zid("neighbours.zid", &n.zid)?;
        }
        Ok(())
    }
}
