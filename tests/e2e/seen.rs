//! What an observer session sees of the replication and the global map on the mesh: every
//! robot's latest sub-map index and status, and the master's summary. Used by the tests
//! that wait for "every node holds every sub-map and one digest everywhere".

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{AnyMessage, Header, MapVersion, MissionId, NodeId, SubmapIndex, decode_any};

/// What the observer saw on the mesh.
#[derive(Debug, Default)]
pub struct Seen {
    /// Latest index per robot.
    pub index: BTreeMap<u16, SubmapIndex>,
    /// Every (producer, seq) any index ever listed.
    pub ever: BTreeSet<(u16, u32)>,
    /// Latest map version each robot's status reports.
    pub status_map: BTreeMap<u16, Option<MapVersion>>,
    /// Latest global-map summary: (master, version, sub-map count).
    pub summary: Option<(u16, MapVersion, u32)>,
    /// When each robot's status was last heard.
    pub heard: BTreeMap<u16, Instant>,
}

pub fn listed(index: &SubmapIndex) -> BTreeSet<(u16, u32)> {
    index
        .held
        .iter()
        .flat_map(|h| {
            h.ranges
                .iter()
                .flat_map(move |r| (r.first..=r.last).map(move |seq| (h.robot.0, seq)))
        })
        .collect()
}

impl Seen {
    /// One line per robot for a failure message.
    pub fn describe(&self) -> String {
        let mut out = format!(
            "summary {:?}; ever {} sub-maps",
            self.summary,
            self.ever.len()
        );
        for (r, i) in &self.index {
            out += &format!(
                "\n robot {r}: lists {} (count {}), master {:?}, status map {:?}",
                listed(i).len(),
                i.count,
                i.master,
                self.status_map.get(r)
            );
        }
        out
    }

    /// Every robot's latest index lists exactly what was ever listed.
    pub fn sets_complete(&self) -> bool {
        self.index.len() == 3
            && self
                .index
                .values()
                .all(|i| listed(i) == self.ever && i.count as usize == self.ever.len())
    }

    /// Every robot reports the summary's version, and the summary covers every sub-map.
    pub fn digests_agree(&self) -> bool {
        let Some((_, version, count)) = &self.summary else {
            return false;
        };
        self.status_map.len() == 3
            && self
                .status_map
                .values()
                .all(|m| m.as_ref() == Some(version))
            && *count as usize == self.ever.len()
    }
}

/// Subscribes `observer` to `keys`; every sample that decodes goes to `on` with the
/// locked state (samples that do not decode are ignored). The subscribers must be kept.
pub async fn observe_with<T: Send + 'static>(
    observer: &zenoh::Session,
    keys: impl IntoIterator<Item = String>,
    state: &Arc<Mutex<T>>,
    on: impl Fn(&mut T, Header, AnyMessage) + Clone + Send + Sync + 'static,
) -> Vec<zenoh::pubsub::Subscriber<()>> {
    let mut subs = Vec::new();
    for key in keys {
        let state = state.clone();
        let on = on.clone();
        subs.push(
            observer
                .declare_subscriber(key)
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes();
                    if let Ok((h, msg)) = decode_any(&bytes) {
                        on(&mut state.lock().unwrap(), h, msg);
                    }
                })
                .await
                .unwrap(),
        );
    }
    subs
}

/// Subscribes `observer` to every robot's status and sub-map index and to the global map
/// summary; the subscribers must be kept.
pub async fn observe(
    observer: &zenoh::Session,
    mission: &MissionId,
) -> (Arc<Mutex<Seen>>, Vec<zenoh::pubsub::Subscriber<()>>) {
    let seen: Arc<Mutex<Seen>> = Arc::default();
    let keys = [
        keys::all_robots(mission, Topic::Status),
        keys::global_map(mission),
        keys::all_submap_indexes(mission),
    ];
    let subs = observe_with(observer, keys, &seen, |s: &mut Seen, h, msg| {
        match (h.sender, msg) {
            (NodeId::Robot(r), AnyMessage::Status(st)) => {
                s.status_map.insert(r.0, st.map);
                s.heard.insert(r.0, Instant::now());
            }
            (NodeId::Robot(r), AnyMessage::SubmapIndex(i)) => {
                let l = listed(&i);
                s.ever.extend(l);
                s.index.insert(r.0, i);
            }
            (_, AnyMessage::GlobalMapSummary(g)) => {
                s.summary = Some((g.master.0, g.version, g.submap_count));
            }
            _ => {}
        }
    })
    .await;
    (seen, subs)
}

/// Polls `check` on what was seen every 20 ms; panics with the picture after `within`.
pub async fn wait_seen(
    seen: &Mutex<Seen>,
    what: &str,
    within: Duration,
    check: impl Fn(&Seen) -> bool,
) -> Duration {
    let start = Instant::now();
    loop {
        {
            let s = seen.lock().unwrap();
            if check(&s) {
                return start.elapsed();
            }
            assert!(
                start.elapsed() < within,
                "timed out after {within:?} waiting for: {what}\n{}",
                s.describe()
            );
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The producers of every sub-map seen so far.
pub fn producers(s: &Seen) -> BTreeSet<u16> {
    s.ever.iter().map(|(r, _)| *r).collect()
}
