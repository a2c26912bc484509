//! Link telemetry of a router: who its neighbours are, bytes exchanged with each, when each
//! was last seen. The numbers are Zenoh's own: the router queries its admin space
//! (`@/<zid>/router?_stats=true`, needs the `stats` feature) which lists every open
//! transport with its `rx_bytes` / `tx_bytes` counters. A neighbour whose transport
//! closed stays listed with its last counters and last-seen time for `FORGET_AFTER_NS`.

use std::collections::BTreeMap;
use std::time::Duration;

use meshslam_wire::msg::relay::MAX_NEIGHBOURS;
use meshslam_wire::{Neighbour, RelayTelemetry, WhatAmI};
use tracing::{trace, warn};

/// Closed neighbours are reported this long after they were last seen.
pub const FORGET_AFTER_NS: u64 = 60_000_000_000;
const ADMIN_QUERY_TIMEOUT: Duration = Duration::from_millis(800);

/// One open transport as the admin space reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TransportSample {
    pub zid: String,
    pub whatami: WhatAmI,
    pub rx_bytes: u64,
    pub tx_bytes: u64,
}

/// Parses the admin-space JSON of a node (`{"sessions": [{"peer", "whatami", "stats":
/// {"rx_bytes", "tx_bytes"}}]}`); entries without a usable zid are skipped.
pub fn parse_admin_sessions(json: &serde_json::Value) -> Vec<TransportSample> {
    let Some(sessions) = json.get("sessions").and_then(|s| s.as_array()) else {
        return Vec::new();
    };
    sessions
        .iter()
        .filter_map(|s| {
            let zid = s.get("peer")?.as_str()?.to_owned();
            let whatami = match s.get("whatami")?.as_str()? {
                "router" => WhatAmI::Router,
                "peer" => WhatAmI::Peer,
                "client" => WhatAmI::Client,
                _ => return None,
            };
            let counter = |name: &str| {
                s.get("stats")
                    .and_then(|st| st.get(name))
                    .and_then(serde_json::Value::as_u64)
                    .unwrap_or(0)
            };
            Some(TransportSample {
                zid,
                whatami,
                rx_bytes: counter("rx_bytes"),
                tx_bytes: counter("tx_bytes"),
            })
        })
        .collect()
}

/// Neighbours seen so far.
#[derive(Debug, Default, Clone)]
pub struct NeighbourBook {
    entries: BTreeMap<String, Neighbour>,
}

impl NeighbourBook {
    /// Records the transports open at `now_ns` and forgets long-gone neighbours.
    pub fn update(&mut self, now_ns: u64, open: &[TransportSample]) {
        for t in open {
            let entry = self
                .entries
                .entry(t.zid.clone())
                .or_insert_with(|| Neighbour {
                    zid: t.zid.clone(),
                    whatami: t.whatami,
                    bytes_in: 0,
                    bytes_out: 0,
                    last_seen_ns: now_ns,
                });
            entry.whatami = t.whatami;
            // A reconnected neighbour gets a new transport whose counters restart.
            entry.bytes_in = t.rx_bytes;
            entry.bytes_out = t.tx_bytes;
            entry.last_seen_ns = now_ns;
        }
        self.entries
            .retain(|_, n| now_ns.saturating_sub(n.last_seen_ns) <= FORGET_AFTER_NS);
    }

    /// Neighbours, most recently seen first, at most [`MAX_NEIGHBOURS`].
    pub fn neighbours(&self) -> Vec<Neighbour> {
        let mut all: Vec<Neighbour> = self
            .entries
            .values()
            .filter(|n| valid_zid(&n.zid))
            .cloned()
            .collect();
        all.sort_by(|a, b| b.last_seen_ns.cmp(&a.last_seen_ns).then(a.zid.cmp(&b.zid)));
        all.truncate(MAX_NEIGHBOURS);
        all
    }
}

fn valid_zid(zid: &str) -> bool {
    !zid.is_empty()
        && zid.len() <= 32
        && zid
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// Asks this node's own admin space for its open transports and their counters.
pub async fn query_transports(session: &zenoh::Session) -> Vec<TransportSample> {
    // Zenoh's admin-space key (not a meshslam key): `@/<zid>/<whatami>`.
    let selector = format!("@/{}/router?_stats=true", session.zid());
    let replies = match session.get(&selector).timeout(ADMIN_QUERY_TIMEOUT).await {
        Ok(r) => r,
        Err(err) => {
            warn!(%err, "admin-space query failed; telemetry has no neighbours this round");
            return Vec::new();
        }
    };
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => {
                let bytes = sample.payload().to_bytes();
                match serde_json::from_slice::<serde_json::Value>(&bytes) {
                    Ok(json) => out.extend(parse_admin_sessions(&json)),
                    Err(err) => warn!(%err, "admin-space reply is not JSON"),
                }
            }
            Err(err) => trace!(?err, "admin-space error reply"),
        }
    }
    out
}

/// The telemetry message for `book`.
pub fn telemetry(zid: &str, uptime_ns: u64, book: &NeighbourBook) -> RelayTelemetry {
    RelayTelemetry {
        zid: zid.to_owned(),
        uptime_ns,
        neighbours: book.neighbours(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_admin_sessions_with_stats() {
        let json = serde_json::json!({
            "zid": "aa",
            "sessions": [
                {"peer": "1f", "whatami": "peer", "links": [], "stats": {"rx_bytes": 10, "tx_bytes": 20}},
                {"peer": "2e", "whatami": "router"},
                {"peer": "3d", "whatami": "martian"},
            ]
        });
        let got = parse_admin_sessions(&json);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].rx_bytes, 10);
        assert_eq!(got[0].tx_bytes, 20);
        assert_eq!(got[1].whatami, WhatAmI::Router);
        assert_eq!(got[1].rx_bytes, 0);
    }

    #[test]
    fn book_keeps_gone_neighbours_for_a_while() {
        let mut book = NeighbourBook::default();
        let t = |zid: &str, rx| TransportSample {
            zid: zid.into(),
            whatami: WhatAmI::Peer,
            rx_bytes: rx,
            tx_bytes: 0,
        };
        book.update(1_000, &[t("aa", 5), t("bb", 7)]);
        book.update(2_000, &[t("bb", 9)]);
        let n = book.neighbours();
        assert_eq!(n[0].zid, "bb");
        assert_eq!(n[0].bytes_in, 9);
        assert_eq!(n[1].last_seen_ns, 1_000);
        book.update(2_000 + FORGET_AFTER_NS, &[]);
        assert_eq!(book.neighbours().len(), 1);
        let msg = telemetry("ff", 3, &book);
        meshslam_wire::Message::validate(&msg).unwrap();
    }
}
