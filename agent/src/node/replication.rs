//! Sub-map replication: every node holds the finished sub-maps it produced or received
//! (the wire form, [`meshslam_wire::Submap`], identified by content hash), announces its
//! own new ones (all chunks, once), gossips a compact [`SubmapIndex`] and fetches what
//! peers list and it lacks, a bounded number of sub-maps at a time, from one live holder
//! per attempt (the next holder on retry). Chunks travel at [`TrafficClass::Submap`] (the
//! runner sends that class with `Drop` congestion): a lost chunk is fetched again after
//! [`ReplicationOptions::request_timeout_ns`]. A sub-map is held once: a chunk of a held
//! sub-map is a duplicate and ignored; a sub-map arriving with another content hash under
//! a held id is refused (sub-maps are immutable).
//!
//! Every node, the producer included, merges the wire form ([`to_slam`]), so the merge
//! sees bit-identical inputs wherever it runs.
//!
//! Memory: a held sub-map is kept as the chunks it is sent in (its compressed cells,
//! [`HeldSubmap`]), not as decoded cells; whoever needs the cells (the master's merge, the
//! store) decodes it. A copy costs its compressed size, a few kB instead of ~90 kB. With a
//! [`SubmapArchive`] (the node's durable store, [`Replication::set_archive`]) only an index
//! entry per held sub-map stays in memory for good (id, geometry, hash, chunk count) plus a
//! bounded cache of bodies ([`Replication::cache_bytes`], least recently used evicted once
//! the archive says the sub-map is stored); an evicted sub-map is read back when a peer
//! asks for it (and cached again) or when the merge decodes it. Sub-maps not yet stored,
//! and chunks waiting to be sent, stay in memory whatever the bound. An archived entry
//! found damaged on a read is no longer held: it is expected and fetched again from a peer.
//!
//! Repair: a sub-map whose store entry failed its checksum at start is [`Replication::expect`]ed
//! (known to exist, not held). It is fetched like anything else a live peer's index lists,
//! ahead of the rest, and counted as repaired when it arrives. The index keeps listing only
//! what is held (peers must not ask us for it, and the set digest must stay true), but the
//! id is not forgotten: own sub-maps are numbered after every own id held, expected or seen
//! in a peer's index ([`Replication::next_own_seq`]), so a robot whose newest file is
//! corrupt never reuses its id for other content.

mod archive;
mod held;
mod own_grids;
mod resident;

pub use archive::{ArchiveError, StoredSubmap, SubmapArchive};
pub(crate) use held::cut_alike;
pub use held::{DecodeError, HeldSubmap};
pub use own_grids::OwnGrids;

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;

use meshslam_slam::Pose2;
use meshslam_slam::grid::CellIndex;
use meshslam_slam::submap::{FinishedCells, Submap as SlamSubmap, SubmapIndex as SlamIndex};
use meshslam_wire::chunking::DEFAULT_CHUNK_BYTES;
use meshslam_wire::keys;
use meshslam_wire::msg::replication::{MAX_INDEX_RANGES, MAX_REQUEST_SUBMAPS};
use meshslam_wire::{
    Assembler, ChunkError, HeldRanges, Insert, MissionId, RobotId, SeqRange, Submap, SubmapChunk,
    SubmapGeometry, SubmapId, SubmapIndex, SubmapRequest, SubmapWant,
};
use sha2::{Digest, Sha256};

use super::outbox::Outbox;
use super::{Outbound, TrafficClass};
use resident::Resident;

/// Default bound of the bodies kept in memory while an archive holds them
/// ([`Replication::set_archive`]): ~100 sub-maps of ~10 KiB compressed.
pub const DEFAULT_CACHE_BYTES: u64 = 1024 * 1024;

/// Most missing sub-maps considered per poll (bounds the work of a huge index).
const MAX_MISSING_SCAN: usize = 1024;

/// How replication paces itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplicationOptions {
    /// Period of the index gossip.
    pub index_period_ns: u64,
    /// A requested sub-map that made no progress for this long is asked for again (from
    /// the next holder).
    pub request_timeout_ns: u64,
    /// Most sub-maps being fetched at once.
    pub max_inflight: usize,
    /// Most chunks sent per `poll` (own announcements and answers to requests): bounds a
    /// burst; the runner's budget paces the rest.
    pub max_chunks_per_poll: usize,
    /// Most chunks waiting to be sent; beyond it requests are dropped (askers retry).
    pub max_send_queue: usize,
    /// Most partial sub-maps being assembled; chunks of further ones are dropped.
    pub max_assemblies: usize,
    /// A peer's index older than this is not trusted for fetching.
    pub peer_index_max_age_ns: u64,
    /// Compressed cell bytes per chunk.
    pub chunk_bytes: usize,
}

impl Default for ReplicationOptions {
    fn default() -> Self {
        Self {
            index_period_ns: 1_000_000_000,
            request_timeout_ns: 3_000_000_000,
            max_inflight: 8,
            max_chunks_per_poll: 8,
            max_send_queue: 1024,
            max_assemblies: 64,
            peer_index_max_age_ns: 5_000_000_000,
            chunk_bytes: DEFAULT_CHUNK_BYTES,
        }
    }
}

/// Counters of the replication (for status, benchmarks and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplicationCounters {
    pub own_submaps: u64,
    pub received_submaps: u64,
    pub restored_submaps: u64,
    /// Expected sub-maps (lost from the store) that arrived again from a peer.
    pub repaired_submaps: u64,
    pub chunks_in: u64,
    pub duplicate_chunks: u64,
    pub bad_chunks: u64,
    pub conflicting_submaps: u64,
    pub chunks_out: u64,
    pub chunk_bytes_out: u64,
    pub requests_out: u64,
    pub requests_in: u64,
    pub retries: u64,
    pub send_queue_drops: u64,
    /// Bodies dropped from memory (stored in the archive).
    pub evicted: u64,
    /// Bodies read back from the archive to serve a peer.
    pub reloaded: u64,
    /// Archived sub-maps whose entry was found damaged (then fetched again).
    pub archive_lost: u64,
}

#[derive(Debug)]
struct Inflight {
    since_ns: u64,
    attempts: u32,
}

#[derive(Debug)]
struct PeerIndex {
    heard_ns: u64,
    index: SubmapIndex,
}

/// See the module docs.
#[derive(Debug)]
pub struct Replication {
    me: RobotId,
    options: ReplicationOptions,
    held: BTreeMap<SubmapId, Arc<HeldSubmap>>,
    /// Known to exist (the store lost them), not held: fetched first.
    expected: BTreeSet<SubmapId>,
    assembling: BTreeMap<SubmapId, Assembler>,
    inflight: BTreeMap<SubmapId, Inflight>,
    peers: BTreeMap<RobotId, PeerIndex>,
    send: VecDeque<(SubmapId, u16)>,
    queued: BTreeSet<(SubmapId, u16)>,
    /// Sub-maps newly held (own or received, not restored) not yet taken by the caller.
    fresh: Vec<SubmapId>,
    next_index_ns: u64,
    counters: ReplicationCounters,
    /// Where evicted bodies are read back from; none: every body stays in memory.
    archive: Option<Arc<dyn SubmapArchive>>,
    /// Most bytes of bodies kept in memory while the archive holds them.
    cache_bytes: u64,
    resident: Resident,
}

impl Replication {
    pub fn new(me: RobotId, options: ReplicationOptions) -> Self {
        Self {
            me,
            options,
            held: BTreeMap::new(),
            expected: BTreeSet::new(),
            assembling: BTreeMap::new(),
            inflight: BTreeMap::new(),
            peers: BTreeMap::new(),
            send: VecDeque::new(),
            queued: BTreeSet::new(),
            fresh: Vec::new(),
            next_index_ns: 0,
            counters: ReplicationCounters::default(),
            archive: None,
            cache_bytes: DEFAULT_CACHE_BYTES,
            resident: Resident::default(),
        }
    }

    /// Lets bodies leave memory once `archive` stores them, keeping at most `cache_bytes`
    /// of them (least recently used evicted first, at each [`Self::poll`]).
    pub fn set_archive(&mut self, archive: Arc<dyn SubmapArchive>, cache_bytes: u64) {
        self.archive = Some(archive);
        self.cache_bytes = cache_bytes;
    }

    /// The archive, if any (kept when the options are replaced).
    pub fn archive(&self) -> Option<(Arc<dyn SubmapArchive>, u64)> {
        self.archive
            .as_ref()
            .map(|a| (Arc::clone(a), self.cache_bytes))
    }

    /// The bound of the bodies cache (bytes).
    pub fn cache_bytes(&self) -> u64 {
        self.cache_bytes
    }

    /// Bytes and count of the bodies in memory.
    pub fn resident(&self) -> (u64, usize) {
        (self.resident.bytes(), self.resident.len())
    }

    pub fn counters(&self) -> ReplicationCounters {
        self.counters
    }

    /// Every held sub-map, in id order.
    pub fn held(&self) -> impl Iterator<Item = (&SubmapId, &Arc<HeldSubmap>)> {
        self.held.iter()
    }

    pub fn holds(&self, id: SubmapId) -> bool {
        self.held.contains_key(&id)
    }

    pub fn len(&self) -> usize {
        self.held.len()
    }

    pub fn is_empty(&self) -> bool {
        self.held.is_empty()
    }

    /// Heap bytes of the held sub-maps: their bodies in memory and the index entries
    /// (an estimate from sizes).
    pub fn held_bytes(&self) -> u64 {
        let entry = std::mem::size_of::<HeldSubmap>() + std::mem::size_of::<SubmapId>() + 48;
        self.held
            .values()
            .map(|h| h.heap_bytes() + entry as u64)
            .sum()
    }

    /// The highest seq of `robot`'s sub-maps held, if any.
    pub fn last_seq_of(&self, robot: RobotId) -> Option<u32> {
        self.held
            .range(
                SubmapId { robot, seq: 0 }..=SubmapId {
                    robot,
                    seq: u32::MAX,
                },
            )
            .next_back()
            .map(|(id, _)| id.seq)
    }

    /// The wire seq of this robot's next own sub-map: after every own id held, expected
    /// (lost from the store, to be fetched again) or listed in a peer's index.
    pub fn next_own_seq(&self) -> u32 {
        let me = self.me;
        let held = self.last_seq_of(me);
        let expected = self
            .expected
            .range(
                SubmapId { robot: me, seq: 0 }..=SubmapId {
                    robot: me,
                    seq: u32::MAX,
                },
            )
            .next_back()
            .map(|id| id.seq);
        let peers = self
            .peers
            .values()
            .flat_map(|p| p.index.held.iter())
            .filter(|h| h.robot == me)
            .filter_map(|h| h.ranges.iter().map(|r| r.last).max());
        held.into_iter()
            .chain(expected)
            .chain(peers)
            .max()
            .map_or(0, |s| s.saturating_add(1))
    }

    /// A sub-map known to exist that is not held (its store entry was corrupt): fetched
    /// again, first, from any live peer that lists it.
    pub fn expect(&mut self, id: SubmapId) {
        if !self.held.contains_key(&id) {
            self.expected.insert(id);
        }
    }

    /// Expected sub-maps not yet back.
    pub fn expected(&self) -> impl Iterator<Item = &SubmapId> {
        self.expected.iter()
    }

    /// Sub-maps newly held since the last call (own and received, not restored), for the
    /// store, decoded.
    pub fn take_fresh(&mut self) -> Vec<Arc<Submap>> {
        let ids = std::mem::take(&mut self.fresh);
        ids.into_iter()
            .filter_map(|id| {
                let h = self.held.get(&id)?;
                match h.decode() {
                    Ok(s) => Some(Arc::new(s)),
                    Err(err) => {
                        tracing::error!(%err, robot = %id.robot, seq = id.seq, "a held sub-map cannot be decoded; not stored");
                        None
                    }
                }
            })
            .collect()
    }

    /// The latest index heard from each peer (robot, when, index).
    pub fn peer_indexes(&self) -> impl Iterator<Item = (RobotId, u64, &SubmapIndex)> {
        self.peers.iter().map(|(r, p)| (*r, p.heard_ns, &p.index))
    }

    /// A sub-map this robot finished: held, and all its chunks announced once.
    pub fn add_own(&mut self, submap: Submap) {
        let id = submap.id;
        if self.insert(submap, None, true) {
            self.counters.own_submaps += 1;
            let count = self.held.get(&id).map_or(0, |h| h.chunk_count());
            for i in 0..count {
                self.enqueue(id, i);
            }
        }
    }

    /// A sub-map read back from the store at start: held, not announced (peers fetch it
    /// through the index if they lack it).
    pub fn restore(&mut self, submap: Submap) {
        if self.insert(submap, None, false) {
            self.counters.restored_submaps += 1;
        }
    }

    /// A sub-map the archive holds, restored at start without its body (the store checked
    /// it against its content hash): held as an index entry, read back on demand like an
    /// evicted one, so opening a large store does not bring every sub-map into memory.
    /// Without an archive, or when the entry is cut otherwise than this node cuts chunks,
    /// the body is read back once, restored as by [`Self::restore`] and evicted again
    /// within the cache bound. Returns whether it is now held.
    pub fn restore_stored(&mut self, stored: &StoredSubmap) -> bool {
        let Some(archive) = self.archive.clone() else {
            return false;
        };
        let id = stored.id;
        if let Some(h) = self.held.get(&id) {
            if h.content_hash() != stored.content_hash {
                self.counters.conflicting_submaps += 1;
                tracing::warn!(robot = %id.robot, seq = id.seq, "a stored sub-map has another content than the one held; refused");
            }
            return false;
        }
        if stored.chunk_bytes != Some(self.options.chunk_bytes) {
            let back = archive
                .load(id)
                .map_err(|e| e.to_string())
                .and_then(|c| meshslam_wire::reassemble(&c).map_err(|e| e.to_string()));
            return match back {
                Ok(s) if s.id == id && s.content_hash() == stored.content_hash => {
                    let held = self.insert(s, None, false);
                    if held {
                        self.counters.restored_submaps += 1;
                        self.evict();
                    }
                    held
                }
                Ok(_) => {
                    tracing::warn!(robot = %id.robot, seq = id.seq, "stored sub-map holds another sub-map or content; fetching it again");
                    self.lose(id);
                    false
                }
                Err(reason) => {
                    tracing::warn!(robot = %id.robot, seq = id.seq, %reason, "stored sub-map unreadable; fetching it again");
                    self.lose(id);
                    false
                }
            };
        }
        self.expected.remove(&id);
        let held = HeldSubmap::stored(
            id,
            stored.geometry,
            stored.content_hash,
            stored.chunk_count,
            archive,
        );
        self.held.insert(id, Arc::new(held));
        self.assembling.remove(&id);
        self.inflight.remove(&id);
        self.counters.restored_submaps += 1;
        true
    }

    /// Inserts a complete sub-map (with the chunks it came in, if received); false if it
    /// was held already or conflicts.
    fn insert(&mut self, submap: Submap, chunks: Option<Vec<SubmapChunk>>, fresh: bool) -> bool {
        let id = submap.id;
        let hash = submap.content_hash();
        if let Some(h) = self.held.get(&id) {
            if h.content_hash() != hash {
                self.counters.conflicting_submaps += 1;
                tracing::warn!(
                    robot = %id.robot,
                    seq = id.seq,
                    "a sub-map arrived with another content than the one held; refused"
                );
            }
            return false;
        }
        if self.expected.remove(&id) {
            self.counters.repaired_submaps += 1;
            tracing::warn!(robot = %id.robot, seq = id.seq, "sub-map lost from the store fetched again from a peer");
        }
        if fresh {
            self.fresh.push(id);
        }
        let held = HeldSubmap::new(submap, chunks, self.options.chunk_bytes);
        self.resident.touch(id, held.heap_bytes());
        self.held.insert(id, Arc::new(held));
        self.assembling.remove(&id);
        self.inflight.remove(&id);
        true
    }

    /// A chunk from the mesh. Returns the sub-map's id when it completed one.
    pub fn on_chunk(&mut self, now_ns: u64, chunk: SubmapChunk) -> Option<SubmapId> {
        self.counters.chunks_in += 1;
        let id = chunk.submap;
        if let Some(h) = self.held.get(&id) {
            if h.content_hash() == chunk.content_hash {
                self.counters.duplicate_chunks += 1;
            } else {
                self.counters.conflicting_submaps += 1;
                tracing::warn!(robot = %id.robot, seq = id.seq, "chunk of a held sub-map with another content hash; dropped");
            }
            return None;
        }
        if !self.assembling.contains_key(&id) {
            if self.assembling.len() >= self.options.max_assemblies {
                tracing::trace!(robot = %id.robot, seq = id.seq, "too many partial sub-maps; chunk dropped");
                return None;
            }
            match Assembler::new(&chunk) {
                Ok(a) => {
                    self.assembling.insert(id, a);
                }
                Err(err) => {
                    self.bad_chunk(id, &err);
                    return None;
                }
            }
        }
        let asm = self.assembling.get_mut(&id)?;
        match asm.insert(chunk) {
            Ok(Insert::Duplicate) => {
                self.counters.duplicate_chunks += 1;
                None
            }
            Ok(Insert::Stored) => {
                if let Some(f) = self.inflight.get_mut(&id) {
                    f.since_ns = now_ns;
                }
                None
            }
            Ok(Insert::Complete) => {
                let asm = self.assembling.remove(&id)?;
                match asm.finish_with_chunks() {
                    Ok((submap, chunks)) => {
                        if self.insert(submap, Some(chunks), true) {
                            self.counters.received_submaps += 1;
                            tracing::debug!(robot = %id.robot, seq = id.seq, "sub-map received");
                            Some(id)
                        } else {
                            None
                        }
                    }
                    Err(err) => {
                        self.bad_chunk(id, &err);
                        None
                    }
                }
            }
            Err(err) => {
                // A chunk that does not fit the others: start over (fetched again).
                self.assembling.remove(&id);
                self.bad_chunk(id, &err);
                None
            }
        }
    }

    fn bad_chunk(&mut self, id: SubmapId, err: &ChunkError) {
        self.counters.bad_chunks += 1;
        tracing::warn!(robot = %id.robot, seq = id.seq, %err, "bad sub-map chunk; the sub-map will be fetched again");
    }

    /// A peer's index.
    pub fn on_index(&mut self, now_ns: u64, from: RobotId, index: SubmapIndex) {
        if from == self.me {
            return;
        }
        self.peers.insert(
            from,
            PeerIndex {
                heard_ns: now_ns,
                index,
            },
        );
    }

    /// A request addressed to this robot: queue the chunks it asks for that we hold.
    pub fn on_request(&mut self, request: &SubmapRequest) {
        self.counters.requests_in += 1;
        for want in &request.wants {
            let Some(count) = self.held.get(&want.submap).map(|h| h.chunk_count()) else {
                continue;
            };
            if want.chunks.is_empty() {
                for i in 0..count {
                    self.enqueue(want.submap, i);
                }
            } else {
                for &i in want.chunks.iter().filter(|&&i| i < count) {
                    self.enqueue(want.submap, i);
                }
            }
        }
    }

    fn enqueue(&mut self, id: SubmapId, chunk: u16) {
        if self.queued.contains(&(id, chunk)) {
            return;
        }
        if self.send.len() >= self.options.max_send_queue {
            self.counters.send_queue_drops += 1;
            return;
        }
        self.queued.insert((id, chunk));
        self.send.push_back((id, chunk));
    }

    /// The index this node gossips (election fields filled in by the caller).
    pub fn index(&self) -> SubmapIndex {
        let mut held: Vec<HeldRanges> = Vec::new();
        let mut h = Sha256::new();
        h.update(b"meshslam-submap-set-v1\0");
        for (id, entry) in &self.held {
            h.update(id.robot.0.to_le_bytes());
            h.update(id.seq.to_le_bytes());
            h.update(entry.content_hash());
            let same_robot = held.last().is_some_and(|l| l.robot == id.robot);
            if !same_robot {
                held.push(HeldRanges {
                    robot: id.robot,
                    ranges: Vec::new(),
                });
            }
            if let Some(last) = held.last_mut() {
                let extends = last
                    .ranges
                    .last()
                    .is_some_and(|r| u64::from(r.last) + 1 == u64::from(id.seq));
                if extends && let Some(r) = last.ranges.last_mut() {
                    r.last = id.seq;
                } else if last.ranges.len() < MAX_INDEX_RANGES {
                    last.ranges.push(SeqRange {
                        first: id.seq,
                        last: id.seq,
                    });
                }
            }
        }
        let full: [u8; 32] = h.finalize().into();
        let mut set_digest = [0u8; 8];
        set_digest.copy_from_slice(&full[..8]);
        SubmapIndex {
            held,
            count: u32::try_from(self.held.len()).unwrap_or(u32::MAX),
            set_digest,
            may_be_master: false,
            master: None,
            candidates: Vec::new(),
        }
    }

    /// A peer's latest index, however old.
    pub fn peer_latest(&self, robot: RobotId) -> Option<&SubmapIndex> {
        self.peers.get(&robot).map(|p| &p.index)
    }

    /// Whether the periodic index is due (the caller then publishes [`Self::index`]).
    pub fn index_due(&mut self, now_ns: u64) -> bool {
        if now_ns < self.next_index_ns {
            return false;
        }
        self.next_index_ns = now_ns + self.options.index_period_ns;
        true
    }

    /// Requests for what live peers hold and we lack, and the chunks due to be sent.
    pub fn poll(
        &mut self,
        now_ns: u64,
        mission: &MissionId,
        alive: &BTreeSet<RobotId>,
        outbox: &mut Outbox,
        out: &mut Vec<Outbound>,
    ) {
        self.take_damaged();
        self.request_missing(now_ns, mission, alive, outbox, out);
        self.send_chunks(mission, outbox, out);
        self.evict();
    }

    /// Archived sub-maps the archive found damaged: no longer held, fetched again first.
    fn take_damaged(&mut self) {
        let Some(archive) = &self.archive else {
            return;
        };
        for id in archive.take_damaged() {
            match self.held.get(&id).map(|h| h.is_resident()) {
                Some(false) => self.lose(id),
                // Still in memory: stored again.
                Some(true) if !self.fresh.contains(&id) => self.fresh.push(id),
                _ => {}
            }
        }
    }

    /// An archived sub-map that cannot be read back: no longer held (the index stops
    /// listing it), expected, so it is fetched again from a peer ahead of the rest.
    fn lose(&mut self, id: SubmapId) {
        self.held.remove(&id);
        self.resident.remove(id);
        self.expected.insert(id);
        self.counters.archive_lost += 1;
        tracing::warn!(robot = %id.robot, seq = id.seq, "a stored sub-map was damaged; fetching it again from a peer");
    }

    /// Drops the least recently used bodies the archive stores until the cache is within
    /// its bound (sub-maps not yet stored and chunks queued to be sent stay).
    fn evict(&mut self) {
        let Some(archive) = &self.archive else {
            return;
        };
        if self.resident.bytes() <= self.cache_bytes {
            return;
        }
        for id in self.resident.oldest_first() {
            if self.resident.bytes() <= self.cache_bytes {
                break;
            }
            let Some(h) = self.held.get(&id) else {
                self.resident.remove(id);
                continue;
            };
            let queued = self.queued.range((id, 0)..=(id, u16::MAX)).next().is_some();
            if queued || !h.evictable() || !archive.is_stored(id) {
                continue;
            }
            let shell = Arc::new(h.archived(Arc::clone(archive)));
            self.held.insert(id, shell);
            self.resident.remove(id);
            self.counters.evicted += 1;
        }
    }

    /// The held sub-map with its body in memory: read back from the archive (and cached)
    /// when evicted; `None` when it is not held or its entry turned out damaged.
    fn resident_body(&mut self, id: SubmapId) -> Option<Arc<HeldSubmap>> {
        let h = Arc::clone(self.held.get(&id)?);
        if h.is_resident() {
            self.resident.touch(id, h.heap_bytes());
            return Some(h);
        }
        let archive = Arc::clone(self.archive.as_ref()?);
        let loaded = archive
            .load(id)
            .and_then(|chunks| h.reloaded(chunks, self.options.chunk_bytes));
        match loaded {
            Ok(back) => {
                let back = Arc::new(back);
                self.counters.reloaded += 1;
                self.resident.touch(id, back.heap_bytes());
                self.held.insert(id, Arc::clone(&back));
                Some(back)
            }
            Err(ArchiveError::Io { reason, .. }) => {
                // Maybe passing (the entry was not found damaged): asked again later.
                tracing::warn!(robot = %id.robot, seq = id.seq, %reason, "cannot read a stored sub-map now; not sent");
                None
            }
            Err(err) => {
                tracing::warn!(%err, "stored sub-map unreadable");
                self.lose(id);
                None
            }
        }
    }

    fn request_missing(
        &mut self,
        now_ns: u64,
        mission: &MissionId,
        alive: &BTreeSet<RobotId>,
        outbox: &mut Outbox,
        out: &mut Vec<Outbound>,
    ) {
        // Timed-out fetches are retried (the holder choice rotates with the attempt).
        let timeout = self.options.request_timeout_ns;
        let retry: BTreeSet<SubmapId> = self
            .inflight
            .iter()
            .filter(|(_, f)| now_ns.saturating_sub(f.since_ns) > timeout)
            .map(|(id, _)| *id)
            .collect();
        // What live peers with a fresh index hold and we lack, with its holders.
        let mut missing: BTreeMap<SubmapId, Vec<RobotId>> = BTreeMap::new();
        for (&peer, p) in &self.peers {
            if !alive.contains(&peer)
                || now_ns.saturating_sub(p.heard_ns) > self.options.peer_index_max_age_ns
            {
                continue;
            }
            for h in &p.index.held {
                for r in &h.ranges {
                    for seq in r.first..=r.last {
                        let id = SubmapId {
                            robot: h.robot,
                            seq,
                        };
                        if !self.held.contains_key(&id) {
                            missing.entry(id).or_default().push(peer);
                        }
                        if missing.len() >= MAX_MISSING_SCAN {
                            break;
                        }
                    }
                }
            }
        }
        // Fetches whose every holder is gone are dropped (another holder may appear).
        self.inflight.retain(|id, _| missing.contains_key(id));
        let mut by_holder: BTreeMap<RobotId, Vec<SubmapWant>> = BTreeMap::new();
        // Expected (lost) sub-maps first, then the rest in id order.
        let order = missing
            .iter()
            .filter(|(id, _)| self.expected.contains(*id))
            .chain(
                missing
                    .iter()
                    .filter(|(id, _)| !self.expected.contains(*id)),
            );
        for (id, holders) in order {
            let attempts = if let Some(f) = self.inflight.get_mut(id) {
                if !retry.contains(id) {
                    continue;
                }
                f.attempts += 1;
                f.since_ns = now_ns;
                let a = f.attempts;
                self.counters.retries += 1;
                a
            } else {
                if self.inflight.len() >= self.options.max_inflight {
                    continue;
                }
                self.inflight.insert(
                    *id,
                    Inflight {
                        since_ns: now_ns,
                        attempts: 0,
                    },
                );
                0
            };
            let holder = holders[attempts as usize % holders.len()];
            let chunks = self
                .assembling
                .get(id)
                .map(Assembler::missing)
                .unwrap_or_default();
            let wants = by_holder.entry(holder).or_default();
            if wants.len() < MAX_REQUEST_SUBMAPS {
                wants.push(SubmapWant {
                    submap: *id,
                    chunks,
                });
            }
        }
        for (holder, wants) in by_holder {
            self.counters.requests_out += 1;
            outbox.push(
                out,
                keys::submap_request(mission, holder),
                now_ns,
                SubmapRequest { wants },
                TrafficClass::Submap,
            );
        }
    }

    fn send_chunks(&mut self, mission: &MissionId, outbox: &mut Outbox, out: &mut Vec<Outbound>) {
        let mut sent = 0;
        while sent < self.options.max_chunks_per_poll {
            let Some((id, index)) = self.send.pop_front() else {
                break;
            };
            self.queued.remove(&(id, index));
            let Some(h) = self.resident_body(id) else {
                continue;
            };
            let Some(chunk) = h.chunks().get(usize::from(index)).cloned() else {
                continue;
            };
            self.counters.chunks_out += 1;
            self.counters.chunk_bytes_out += chunk.cells.len() as u64;
            // The stamp of a chunk is its place in the sub-map: stable across re-sends.
            outbox.push(
                out,
                keys::submap(mission, id.robot, id.seq),
                u64::from(index),
                chunk,
                TrafficClass::Submap,
            );
            sent += 1;
        }
    }
}

/// Why a sub-map could not be put on the wire.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    #[error("sub-map {0} has no known cell")]
    Empty(u32),
    #[error("sub-map {seq}: {source}")]
    Wire {
        seq: u32,
        #[source]
        source: ChunkError,
    },
}

/// A finished local sub-map as the wire carries it: its exact form
/// ([`FinishedCells`]: the box of its known cells, log-odds steps, the occupied cells'
/// endpoint means), anchored at `local_from_submap`. Local SLAM's finished grids are
/// already in that form, so [`to_slam`] of the result is bit for bit the producer's grid.
#[allow(clippy::cast_possible_truncation)]
pub fn to_wire(
    robot: RobotId,
    seq: u32,
    submap: &SlamSubmap,
    local_from_submap: &Pose2,
) -> Result<Submap, ConvertError> {
    let cells = FinishedCells::of_grid(&submap.grid).ok_or(ConvertError::Empty(seq))?;
    let res = f64::from(cells.resolution_m);
    let geometry = SubmapGeometry {
        anchor_x_m: local_from_submap.x_m as f32,
        anchor_y_m: local_from_submap.y_m as f32,
        anchor_theta_rad: local_from_submap.theta_rad as f32,
        origin_x_m: (f64::from(cells.min_cell.x) * res) as f32,
        origin_y_m: (f64::from(cells.min_cell.y) * res) as f32,
        resolution_m: cells.resolution_m,
        width: cells.width,
        height: cells.height,
    };
    Submap::with_hit_offsets(
        SubmapId { robot, seq },
        geometry,
        cells.log_odds_steps,
        cells.hit_offsets,
    )
    .map_err(|source| ConvertError::Wire { seq, source })
}

/// A wire sub-map's exact form (its cells and offsets, the box placed by its origin).
pub fn finished_cells(submap: &Submap) -> FinishedCells {
    let g = submap.geometry();
    let res = f64::from(g.resolution_m);
    #[allow(clippy::cast_possible_truncation)]
    let x0 = (f64::from(g.origin_x_m) / res).round() as i32;
    #[allow(clippy::cast_possible_truncation)]
    let y0 = (f64::from(g.origin_y_m) / res).round() as i32;
    FinishedCells {
        resolution_m: g.resolution_m,
        min_cell: CellIndex::new(x0, y0),
        width: g.width,
        height: g.height,
        log_odds_steps: submap.log_odds().to_vec(),
        hit_offsets: submap.hit_offsets().to_vec(),
    }
}

/// A wire sub-map as the merge takes it: the grid rebuilt from its exact form (the
/// producer's grid, bit for bit) and the anchor as `robot_from_submap` (the robot's local
/// frame).
pub fn to_slam(submap: &Submap) -> (Arc<SlamSubmap>, Pose2) {
    slam_submap(submap, &finished_cells(submap))
}

/// [`to_slam`] as the master's merge takes it: the same log-odds without the endpoint
/// means, so the merge matches on cell centres as it did before the wire carried the
/// means (with them its placements change: a mesh test's robot then got stale goals;
/// not investigated, see docs/benchmarks.md).
pub fn to_merge_slam(submap: &Submap) -> (Arc<SlamSubmap>, Pose2) {
    let mut cells = finished_cells(submap);
    cells.hit_offsets.clear();
    slam_submap(submap, &cells)
}

fn slam_submap(submap: &Submap, cells: &FinishedCells) -> (Arc<SlamSubmap>, Pose2) {
    let g = submap.geometry();
    let grid = cells.to_grid();
    let pose = Pose2::new(
        f64::from(g.anchor_x_m),
        f64::from(g.anchor_y_m),
        f64::from(g.anchor_theta_rad),
    );
    let slam = SlamSubmap {
        id: SlamIndex(submap.id.seq),
        local_from_submap: pose,
        grid,
        num_scans: 0,
        finished: true,
    };
    (Arc::new(slam), pose)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use meshslam_wire::{NodeId, decode};

    /// A test sub-map whose cells compress badly (several chunks).
    pub(crate) fn wire_submap(robot: u16, seq: u32, salt: u8) -> Submap {
        let geometry = SubmapGeometry {
            anchor_x_m: 1.0,
            anchor_y_m: -2.0,
            anchor_theta_rad: 0.3,
            origin_x_m: -3.0,
            origin_y_m: -1.0,
            resolution_m: 0.05,
            width: 300,
            height: 200,
        };
        // Pseudo-random cells: compress badly, so the sub-map takes several chunks.
        let mut x = u64::from(seq) * 7919 + u64::from(salt) + u64::from(robot) * 104_729;
        let cells = (0..300 * 200)
            .map(|_| {
                x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                (x >> 56) as i8
            })
            .collect();
        Submap::new(
            SubmapId {
                robot: RobotId(robot),
                seq,
            },
            geometry,
            cells,
        )
        .unwrap()
    }

    fn m() -> MissionId {
        MissionId::new("t").unwrap()
    }

    /// Delivers every chunk in `out` to `to` (a perfect link).
    fn deliver(out: &[Outbound], to: &mut Replication) -> usize {
        let mut n = 0;
        for o in out {
            if let Ok(env) = decode::<SubmapChunk>(&o.bytes) {
                to.on_chunk(0, env.payload);
                n += 1;
            }
        }
        n
    }

    #[test]
    fn own_submaps_are_announced_once_and_received_once() {
        let mut a = Replication::new(RobotId(1), ReplicationOptions::default());
        let mut b = Replication::new(RobotId(2), ReplicationOptions::default());
        let mut oa = Outbox::new(NodeId::Robot(RobotId(1)));
        let s = wire_submap(1, 0, 0);
        a.add_own(s.clone());
        a.add_own(s.clone());
        assert_eq!(a.counters().own_submaps, 1);
        let alive = BTreeSet::new();
        let mut chunks = 0;
        for t in 0..20 {
            let mut out = Vec::new();
            a.poll(t, &m(), &alive, &mut oa, &mut out);
            assert!(out.len() <= ReplicationOptions::default().max_chunks_per_poll);
            chunks += deliver(&out, &mut b);
            // Everything twice: duplicates are recognised.
            deliver(&out, &mut b);
        }
        assert!(chunks > 1, "{chunks} chunks");
        assert!(b.holds(s.id));
        assert_eq!(b.counters().received_submaps, 1);
        assert_eq!(b.counters().duplicate_chunks, chunks as u64);
        assert_eq!(b.take_fresh().len(), 1);
        assert_eq!(a.index().set_digest, b.index().set_digest);
    }

    #[test]
    fn missing_submaps_are_fetched_from_a_live_holder_and_retried() {
        let opts = ReplicationOptions::default();
        let mut a = Replication::new(RobotId(1), opts);
        let mut c = Replication::new(RobotId(3), opts);
        for seq in [0, 1, 2, 5] {
            a.restore(wire_submap(1, seq, 0));
        }
        let idx = a.index();
        assert_eq!(idx.held[0].ranges.len(), 2);
        c.on_index(0, RobotId(1), idx);
        let mut oc = Outbox::new(NodeId::Robot(RobotId(3)));
        let mut oa = Outbox::new(NodeId::Robot(RobotId(1)));
        // Robot 1 not live: nothing asked.
        let mut out = Vec::new();
        c.poll(1, &m(), &BTreeSet::new(), &mut oc, &mut out);
        assert!(out.is_empty());
        let alive: BTreeSet<RobotId> = [RobotId(1)].into();
        c.poll(2, &m(), &alive, &mut oc, &mut out);
        assert_eq!(out.len(), 1);
        // The request is lost: after the timeout it is asked again.
        let mut again = Vec::new();
        c.poll(3, &m(), &alive, &mut oc, &mut again);
        assert!(again.is_empty(), "asked again before the timeout");
        c.poll(
            3 + opts.request_timeout_ns + 1,
            &m(),
            &alive,
            &mut oc,
            &mut again,
        );
        assert_eq!(again.len(), 1);
        assert_eq!(c.counters().retries, 4);
        let req = decode::<SubmapRequest>(&again[0].bytes).unwrap().payload;
        assert_eq!(req.wants.len(), 4);
        a.on_request(&req);
        for t in 0..100 {
            let mut served = Vec::new();
            a.poll(t, &m(), &BTreeSet::new(), &mut oa, &mut served);
            deliver(&served, &mut c);
        }
        assert_eq!(c.len(), 4);
        assert_eq!(c.index(), a.index());
    }

    /// Robot 2 lost its own newest sub-map (seq 1) and an older one (seq 0) from its
    /// store: it still numbers new sub-maps after them, asks for them first, and holds the
    /// same bytes again once robot 1 answers.
    #[test]
    fn lost_own_submaps_keep_their_ids_and_are_fetched_back_first() {
        let opts = ReplicationOptions {
            max_inflight: 1,
            ..ReplicationOptions::default()
        };
        let mut a = Replication::new(RobotId(1), opts);
        let mut b = Replication::new(RobotId(2), opts);
        let lost = [wire_submap(2, 0, 0), wire_submap(2, 1, 0)];
        for s in &lost {
            a.restore(s.clone());
        }
        a.restore(wire_submap(1, 0, 0));
        assert_eq!(b.next_own_seq(), 0);
        b.expect(lost[1].id);
        assert_eq!(b.next_own_seq(), 2, "the lost newest id is not reused");
        b.on_index(0, RobotId(1), a.index());
        assert_eq!(b.next_own_seq(), 2);
        let alive: BTreeSet<RobotId> = [RobotId(1)].into();
        let mut ob = Outbox::new(NodeId::Robot(RobotId(2)));
        let mut oa = Outbox::new(NodeId::Robot(RobotId(1)));
        let mut out = Vec::new();
        b.poll(1, &m(), &alive, &mut ob, &mut out);
        let req = decode::<SubmapRequest>(&out[0].bytes).unwrap().payload;
        assert_eq!(req.wants.len(), 1);
        assert_eq!(
            req.wants[0].submap, lost[1].id,
            "the expected one goes first"
        );
        a.on_request(&req);
        for t in 0..50 {
            let mut served = Vec::new();
            a.poll(t, &m(), &BTreeSet::new(), &mut oa, &mut served);
            deliver(&served, &mut b);
        }
        assert!(b.holds(lost[1].id));
        assert_eq!(b.counters().repaired_submaps, 1);
        assert_eq!(b.expected().count(), 0);
        let back = b.held().find(|(id, _)| **id == lost[1].id).unwrap().1;
        assert_eq!(back.content_hash(), lost[1].content_hash());
        assert_eq!(
            b.take_fresh().len(),
            1,
            "repaired sub-maps are stored again"
        );
    }

    #[test]
    fn wire_form_round_trips_through_the_merge_grid() {
        let w = wire_submap(2, 7, 1);
        let (slam, pose) = to_slam(&w);
        assert!(slam.grid.is_frozen(), "merge grids are kept compact");
        assert!((pose.theta_rad - 0.3).abs() < 1e-6);
        let back = to_wire(RobotId(2), 7, &slam, &pose).unwrap();
        // Cropping to known cells may shrink the box; the cells agree where both have them.
        let (s2, _) = to_slam(&back);
        let mut n = 0;
        slam.grid.for_each_known(|c, l| {
            assert_eq!(s2.grid.log_odds(c).to_bits(), l.to_bits());
            n += 1;
        });
        assert!(n > 50_000);
        assert_eq!(
            to_wire(RobotId(2), 7, &s2, &pose).unwrap(),
            back,
            "a fixed point"
        );
    }

    #[test]
    fn the_producer_and_every_receiver_hold_one_grid() {
        use meshslam_slam::grid::InsertionModel;
        use meshslam_slam::scan::RangeScan;
        assert_eq!(
            meshslam_wire::chunking::LOG_ODDS_STEP.to_bits(),
            meshslam_slam::submap::FINISHED_LOG_ODDS_STEP.to_bits()
        );
        let mut raw = SlamSubmap::new(SlamIndex(4), Pose2::new(1.2, -0.7, 0.4), 0.05, 4096);
        for k in 0..30 {
            let t = f64::from(k) * 0.04;
            let scan = RangeScan {
                stamp_ns: 0,
                robot_from_laser: Pose2::IDENTITY,
                hits_robot_m: (0..90)
                    .map(|i| {
                        let a = f64::from(i) * 0.07 - 3.1;
                        [
                            (2.5 * a.cos() + 0.011 * t) as f32,
                            (1.8 * a.sin() - 0.006 * t) as f32,
                        ]
                    })
                    .collect(),
                misses_robot_m: vec![],
            };
            raw.insert_scan(
                &Pose2::new(t, 0.3 * t, 0.01 * t),
                &scan,
                &InsertionModel::default(),
            );
        }
        // What local SLAM keeps once the sub-map finishes.
        let mine = raw.into_finished();
        let w = to_wire(RobotId(3), 9, &mine, &mine.local_from_submap).unwrap();
        assert!(!w.hit_offsets().is_empty());
        let chunks = meshslam_wire::chunking::split(&w, 1000).unwrap();
        let received = meshslam_wire::chunking::reassemble(&chunks).unwrap();
        let (theirs, _) = to_slam(&received);
        let (a, b) = (&mine.grid, &theirs.grid);
        assert_eq!(a.bounds(), b.bounds());
        assert_eq!(a.resolution_m().to_bits(), b.resolution_m().to_bits());
        assert_eq!(a.heap_bytes(), b.heap_bytes());
        let bounds = a.bounds();
        let mut means = 0;
        for y in bounds.min.y..=bounds.max.y {
            for x in bounds.min.x..=bounds.max.x {
                let c = CellIndex::new(x, y);
                assert_eq!(a.log_odds(c).to_bits(), b.log_odds(c).to_bits());
                assert_eq!(a.hit_mean_m(c), b.hit_mean_m(c));
                means += usize::from(a.hit_mean_m(c).is_some());
            }
        }
        assert!(means > 100, "{means}");
        // And the receiver's re-encoding is the producer's sub-map.
        assert_eq!(
            to_wire(RobotId(3), 9, &theirs, &mine.local_from_submap).unwrap(),
            w
        );
    }
}
