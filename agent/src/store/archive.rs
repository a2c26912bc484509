//! The store as replication's [`SubmapArchive`]: a held sub-map's body may leave memory
//! once its entry is stored, and is read back from it (checksum verified, then checked
//! against the held id and content hash by replication) when a peer or the merge needs it.

use meshslam_wire::{RobotId, SubmapChunk, SubmapId};

use super::{EntryKey, StoreError, StoreReader, submaps};
use crate::node::replication::{ArchiveError, SubmapArchive};

fn key_of(id: SubmapId) -> EntryKey {
    EntryKey {
        robot: u32::from(id.robot.0),
        index: id.seq,
    }
}

impl SubmapArchive for StoreReader {
    fn is_stored(&self, id: SubmapId) -> bool {
        self.contains(key_of(id))
    }

    fn load(&self, id: SubmapId) -> Result<Vec<SubmapChunk>, ArchiveError> {
        match self.get(key_of(id)) {
            Ok(Some(payload)) => {
                submaps::chunks_from_payload(&payload).map_err(|e| ArchiveError::Damaged {
                    id,
                    reason: e.to_string(),
                })
            }
            Ok(None) => Err(ArchiveError::Missing(id)),
            Err(StoreError::Corrupt { reason, .. }) => Err(ArchiveError::Damaged { id, reason }),
            Err(e) => Err(ArchiveError::Io {
                id,
                reason: e.to_string(),
            }),
        }
    }

    fn take_damaged(&self) -> Vec<SubmapId> {
        StoreReader::take_damaged(self)
            .into_iter()
            .filter_map(|k| {
                Some(SubmapId {
                    robot: RobotId(u16::try_from(k.robot).ok()?),
                    seq: k.index,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use std::collections::{BTreeMap, BTreeSet};
    use std::sync::Arc;

    use meshslam_slam::merge::{MapMerger, MergeOptions};
    use meshslam_wire::{MissionId, NodeId, Submap, SubmapRequest, decode};

    use super::*;
    use crate::node::master::MasterOptions;
    use crate::node::merge_job::{MergeJob, MergeState, compute};
    use crate::node::outbox::Outbox;
    use crate::node::replication::tests::wire_submap;
    use crate::node::replication::{Replication, ReplicationOptions};
    use crate::node::{Outbound, TrafficClass};
    use crate::store::SubmapStore;

    fn m() -> MissionId {
        MissionId::new("t").unwrap()
    }

    /// Robot 1 holding `n` own sub-maps, stored in `dir` and evicted (cache `cache`).
    fn stored_robot(
        dir: &std::path::Path,
        n: u32,
        cache: u64,
    ) -> (Replication, SubmapStore, Vec<Submap>) {
        let (mut store, _) = SubmapStore::open(dir).unwrap();
        let mut r = Replication::new(RobotId(1), ReplicationOptions::default());
        r.set_archive(Arc::new(store.reader()), cache);
        let maps: Vec<Submap> = (0..n).map(|seq| wire_submap(1, seq, 3)).collect();
        for s in &maps {
            r.restore(s.clone());
            let p = submaps::to_payload(s).unwrap();
            store.put(submaps::key_of(s), &p).unwrap();
        }
        let mut out = Vec::new();
        let mut o = Outbox::new(NodeId::Robot(RobotId(1)));
        r.poll(0, &m(), &BTreeSet::new(), &mut o, &mut out);
        assert!(out.is_empty());
        (r, store, maps)
    }

    /// Chunks in `out` to `to`.
    fn deliver(out: &[Outbound], to: &mut Replication) {
        for o in out.iter().filter(|o| o.class == TrafficClass::Submap) {
            if let Ok(env) = decode::<meshslam_wire::SubmapChunk>(&o.bytes) {
                to.on_chunk(0, env.payload);
            }
        }
    }

    /// `b` fetches everything `a` (robot 1) lists; returns the largest resident bytes of
    /// `a` seen after a poll.
    fn fetch_all(a: &mut Replication, b: &mut Replication, b_id: u16) -> u64 {
        let alive: BTreeSet<RobotId> = [RobotId(1)].into();
        let mut oa = Outbox::new(NodeId::Robot(RobotId(1)));
        let mut ob = Outbox::new(NodeId::Robot(RobotId(b_id)));
        let mut most = 0;
        for t in 0..400u64 {
            let now = t * 100_000_000;
            b.on_index(now, RobotId(1), a.index());
            let mut asks = Vec::new();
            b.poll(now, &m(), &alive, &mut ob, &mut asks);
            for o in &asks {
                if let Ok(env) = decode::<SubmapRequest>(&o.bytes) {
                    a.on_request(&env.payload);
                }
            }
            let mut served = Vec::new();
            a.poll(now, &m(), &BTreeSet::new(), &mut oa, &mut served);
            most = most.max(a.resident().0);
            deliver(&served, b);
            if b.len() == a.len() && b.index() == a.index() {
                break;
            }
        }
        most
    }

    #[test]
    fn an_evicted_submap_is_served_to_a_peer_and_fed_to_the_merge() {
        let dir = tempfile::tempdir().unwrap();
        let (mut a, _store, maps) = stored_robot(dir.path(), 4, 0);
        assert_eq!(a.resident(), (0, 0), "every stored body left memory");
        assert_eq!(a.counters().evicted, 4);
        assert!(a.held().all(|(_, h)| !h.is_resident()));
        assert!(a.held_bytes() < 4 * 1024, "{}", a.held_bytes());
        // Served to a peer from the store, byte for byte.
        let mut b = Replication::new(RobotId(2), ReplicationOptions::default());
        fetch_all(&mut a, &mut b, 2);
        assert_eq!(b.len(), 4);
        assert_eq!(b.index(), a.index());
        for (s, (_, h)) in maps.iter().zip(b.held()) {
            assert_eq!(h.decode().unwrap(), *s);
        }
        assert_eq!(a.counters().reloaded, 4);
        assert_eq!(a.resident(), (0, 0), "read back, sent, evicted again");
        // Used by the merge: decoded from the store on the merge's side.
        let held: BTreeMap<_, _> = a.held().map(|(id, h)| (*id, Arc::clone(h))).collect();
        let job = MergeJob {
            term: 1,
            state: MergeState::new(MapMerger::new(MergeOptions::default()).unwrap()),
            held,
            decisions: BTreeMap::new(),
            options: Arc::new(MasterOptions {
                max_matches: 0,
                ..MasterOptions::default()
            }),
            me: RobotId(1),
            last: None,
            last_is_own: false,
        };
        let done = compute(job);
        assert_eq!(done.errors, 0);
        assert_eq!(done.state.fed.len(), 4);
        assert_eq!(done.state.merger.stats().submaps, 4);
        assert!(a.held().all(|(_, h)| !h.is_resident()));
    }

    #[test]
    fn the_cache_stays_within_its_bound() {
        let dir = tempfile::tempdir().unwrap();
        let one = wire_submap(1, 0, 3);
        let size = {
            let mut r = Replication::new(RobotId(9), ReplicationOptions::default());
            r.restore(one);
            r.resident().0
        };
        let bound = 3 * size + size / 2;
        let (mut a, _store, _) = stored_robot(dir.path(), 20, bound);
        assert!(a.resident().0 <= bound, "{:?} > {bound}", a.resident());
        assert_eq!(a.resident().1, 3, "the three most recent stay");
        let mut b = Replication::new(RobotId(2), ReplicationOptions::default());
        let most = fetch_all(&mut a, &mut b, 2);
        assert_eq!(b.len(), 20);
        // The 17 evicted ones at least (the 3 cached may have been evicted meanwhile, as
        // the least recently used).
        let reloaded = a.counters().reloaded;
        assert!((17..=20).contains(&reloaded), "{reloaded}");
        // While serving, a sub-map whose chunks are queued stays too: at most the ones in
        // flight on top of the bound.
        assert!(most <= bound + 2 * size, "{most} > {bound} + 2 x {size}");
        assert!(a.resident().0 <= bound, "{:?}", a.resident());
        // Not stored: never evicted, whatever the bound.
        let mut c = Replication::new(RobotId(3), ReplicationOptions::default());
        let (store_c, _) = SubmapStore::open(dir.path().join("c")).unwrap();
        c.set_archive(Arc::new(store_c.reader()), 0);
        c.restore(wire_submap(3, 0, 1));
        let mut o = Outbox::new(NodeId::Robot(RobotId(3)));
        c.poll(0, &m(), &BTreeSet::new(), &mut o, &mut Vec::new());
        assert_eq!(c.resident().1, 1);
    }

    #[test]
    fn a_damaged_archived_submap_is_fetched_again_and_stored_again() {
        let dir = tempfile::tempdir().unwrap();
        let (mut a, mut store, maps) = stored_robot(dir.path(), 3, 0);
        // Another robot holds the same sub-maps.
        let mut c = Replication::new(RobotId(3), ReplicationOptions::default());
        for s in &maps {
            c.restore(s.clone());
        }
        let lost = maps[1].id;
        let file = dir.path().join("objects").join(format!(
            "{}.smap",
            super::super::hex(&store.index()[&submaps::key_of(&maps[1])])
        ));
        let mut bytes = std::fs::read(&file).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0x10;
        std::fs::write(&file, bytes).unwrap();
        // A peer asks robot 1 for it: the read finds the damage.
        a.on_request(&SubmapRequest {
            wants: vec![meshslam_wire::SubmapWant {
                submap: lost,
                chunks: Vec::new(),
            }],
        });
        let mut oa = Outbox::new(NodeId::Robot(RobotId(1)));
        let mut out = Vec::new();
        a.poll(1, &m(), &BTreeSet::new(), &mut oa, &mut out);
        assert!(out.is_empty(), "nothing damaged is sent");
        assert!(!a.holds(lost));
        assert_eq!(a.counters().archive_lost, 1);
        assert_eq!(a.expected().copied().collect::<Vec<_>>(), vec![lost]);
        assert!(dir.path().join("quarantine").read_dir().unwrap().count() == 1);
        // Robot 3 serves it back; it is fresh, and stored again.
        let alive: BTreeSet<RobotId> = [RobotId(3)].into();
        let mut oc = Outbox::new(NodeId::Robot(RobotId(3)));
        for t in 0..50u64 {
            a.on_index(t, RobotId(3), c.index());
            let mut asks = Vec::new();
            a.poll(t, &m(), &alive, &mut oa, &mut asks);
            for o in &asks {
                if let Ok(env) = decode::<SubmapRequest>(&o.bytes) {
                    c.on_request(&env.payload);
                }
            }
            let mut served = Vec::new();
            c.poll(t, &m(), &BTreeSet::new(), &mut oc, &mut served);
            deliver(&served, &mut a);
            if a.holds(lost) {
                break;
            }
        }
        assert!(a.holds(lost));
        assert_eq!(a.counters().repaired_submaps, 1);
        let fresh = a.take_fresh();
        assert_eq!(fresh.len(), 1);
        let p = submaps::to_payload(&fresh[0]).unwrap();
        assert_eq!(
            store.put(submaps::key_of(&fresh[0]), &p).unwrap(),
            crate::store::PutOutcome::Stored
        );
        a.poll(99, &m(), &BTreeSet::new(), &mut oa, &mut Vec::new());
        assert_eq!(a.resident(), (0, 0));
        let back = a.held().find(|(id, _)| **id == lost).unwrap().1;
        assert_eq!(back.decode().unwrap(), maps[1]);
    }

    /// A restart: the store is opened and every entry checked, but no body comes into
    /// memory (only index entries); peers are served and the merge fed from the store,
    /// the same bytes as before the restart.
    #[test]
    fn a_restored_store_stays_on_disk_until_needed() {
        let dir = tempfile::tempdir().unwrap();
        let maps: Vec<Submap> = {
            let (_a, _store, maps) = stored_robot(dir.path(), 12, 0);
            maps
        };
        let (store, restored) =
            crate::store::service::open_and_read(dir.path().to_owned()).unwrap();
        assert_eq!(restored.submaps.len(), 12);
        assert!(restored.lost.is_empty());
        // The cache bound is large: still nothing is read at start.
        let mut a = Replication::new(RobotId(1), ReplicationOptions::default());
        a.set_archive(Arc::new(store.reader()), 1 << 30);
        for s in &restored.submaps {
            assert!(a.restore_stored(s));
        }
        assert_eq!(a.len(), 12);
        assert_eq!(a.counters().restored_submaps, 12);
        assert_eq!(a.resident(), (0, 0), "no body in memory after the restore");
        assert!(a.held_bytes() < 12 * 1024, "{}", a.held_bytes());
        let ids: Vec<_> = maps.iter().map(|s| s.id).collect();
        assert_eq!(a.held().map(|(id, _)| *id).collect::<Vec<_>>(), ids);
        // The same index as a node that restored the decoded sub-maps.
        let mut decoded = Replication::new(RobotId(1), ReplicationOptions::default());
        for s in &maps {
            decoded.restore(s.clone());
        }
        assert_eq!(a.index(), decoded.index());
        // Restored again: ignored.
        assert!(!a.restore_stored(&restored.submaps[0]));
        // A peer gets every sub-map byte for byte; the merge decodes them from the store.
        let mut b = Replication::new(RobotId(2), ReplicationOptions::default());
        fetch_all(&mut a, &mut b, 2);
        assert_eq!(b.len(), 12);
        for (s, (_, h)) in maps.iter().zip(b.held()) {
            assert_eq!(h.decode().unwrap(), *s);
        }
        for (s, (_, h)) in maps.iter().zip(a.held()) {
            assert_eq!(h.decode().unwrap(), *s);
        }
        // Without an archive nothing can be restored by identity.
        let mut none = Replication::new(RobotId(1), ReplicationOptions::default());
        assert!(!none.restore_stored(&restored.submaps[0]));
        // Cut another way than this node cuts: read back once, then evicted again.
        let mut other = Replication::new(
            RobotId(1),
            ReplicationOptions {
                chunk_bytes: 1000,
                ..ReplicationOptions::default()
            },
        );
        other.set_archive(Arc::new(store.reader()), 0);
        for s in &restored.submaps {
            assert!(other.restore_stored(s));
        }
        assert_eq!(other.resident(), (0, 0));
        for (s, (_, h)) in maps.iter().zip(other.held()) {
            assert_eq!(h.decode().unwrap(), *s);
        }
    }
}
