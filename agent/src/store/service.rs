//! The store off the async executor: [`open_and_read`] (blocking: run it under
//! `spawn_blocking`) opens the store and checks every entry, one at a time, keeping only
//! each sub-map's identity ([`StoredSubmap`]: the node reads bodies back on demand, so a
//! large store is not decoded into memory at start); [`StoreWriter`] then owns
//! the store on one named thread fed through a bounded channel, so an `fsync` never stalls
//! the agent's loop.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use meshslam_wire::chunking::DEFAULT_CHUNK_BYTES;
use meshslam_wire::{RobotId, Submap, SubmapId};

use super::{OpenReport, PutOutcome, StoreError, SubmapStore, submaps};
use crate::node::replication::{StoredSubmap, cut_alike};

/// Sub-maps queued for the writer thread at most; more wait in [`StoreWriter`]'s overflow
/// (they are held in memory anyway, as `Arc`s).
pub const WRITE_QUEUE: usize = 64;

/// What the store gave back at start.
#[derive(Debug, Default)]
pub struct Restored {
    /// Every good entry's sub-map, by identity (checked, cells dropped).
    pub submaps: Vec<StoredSubmap>,
    /// Sub-maps whose entry was damaged (the key its header claims), to fetch again.
    pub lost: Vec<SubmapId>,
    /// Damaged entries with no readable key (fetched again only if a peer lists them).
    pub lost_unknown: usize,
    pub report: OpenReport,
}

fn id_of(key: super::EntryKey) -> Option<SubmapId> {
    Some(SubmapId {
        robot: RobotId(u16::try_from(key.robot).ok()?),
        seq: key.index,
    })
}

/// A checked entry's identity: its chunks reassembled (the content hash verified), the
/// cells dropped.
fn stored_of(payload: &[u8]) -> Result<(Submap, StoredSubmap), submaps::PayloadError> {
    let chunks = submaps::chunks_from_payload(payload)?;
    let submap = meshslam_wire::reassemble(&chunks)?;
    let stored = StoredSubmap {
        id: submap.id,
        geometry: submap.geometry(),
        content_hash: submap.content_hash(),
        chunk_count: u16::try_from(chunks.len()).unwrap_or(u16::MAX),
        chunk_bytes: cut_alike(&chunks, DEFAULT_CHUNK_BYTES).then_some(DEFAULT_CHUNK_BYTES),
    };
    Ok((submap, stored))
}

/// Opens the store at `dir` and checks every entry, one at a time (blocking file I/O);
/// only each sub-map's identity is kept. Damaged entries are quarantined (and logged) by
/// the store; their ids come back as lost.
pub fn open_and_read(dir: PathBuf) -> Result<(SubmapStore, Restored), StoreError> {
    let (mut store, report) = SubmapStore::open(dir)?;
    let mut restored = Restored::default();
    let keys: Vec<_> = store.index().keys().copied().collect();
    for key in keys {
        match store.get(key) {
            Ok(Some(payload)) => match stored_of(&payload) {
                Ok((s, stored)) if submaps::key_of(&s) == key => restored.submaps.push(stored),
                Ok((s, _)) => {
                    tracing::warn!(
                        robot = key.robot, index = key.index, holds_robot = %s.id.robot, holds_seq = s.id.seq,
                        "stored entry holds another sub-map than its header says; it will be fetched again"
                    );
                    restored.lost.extend(id_of(key));
                }
                Err(err) => {
                    tracing::warn!(robot = key.robot, index = key.index, %err, "stored sub-map unreadable; it will be fetched again");
                    restored.lost.extend(id_of(key));
                }
            },
            Ok(None) => {}
            // Damaged since open: quarantined by `get`, listed missing below.
            Err(err) => tracing::warn!(%err, "stored sub-map lost; it will be fetched again"),
        }
    }
    for m in store.missing() {
        match m.key.and_then(id_of) {
            Some(id) => restored.lost.push(id),
            None => restored.lost_unknown += 1,
        }
    }
    restored.lost.sort_unstable();
    restored.lost.dedup();
    restored.report = report;
    Ok((store, restored))
}

/// The writer thread's handle (see the module docs).
#[derive(Debug)]
pub struct StoreWriter {
    tx: SyncSender<Arc<Submap>>,
    overflow: VecDeque<Arc<Submap>>,
    thread: JoinHandle<()>,
}

impl StoreWriter {
    /// Moves `store` to a new thread named `store-writer`; `written` counts entries stored.
    pub fn spawn(store: SubmapStore, written: Arc<AtomicU64>) -> std::io::Result<Self> {
        let (tx, rx) = sync_channel(WRITE_QUEUE);
        let thread = std::thread::Builder::new()
            .name("store-writer".into())
            .spawn(move || write_loop(store, &rx, &written))?;
        Ok(Self {
            tx,
            overflow: VecDeque::new(),
            thread,
        })
    }

    /// Queues sub-maps to store without blocking (what the channel cannot take waits here
    /// and goes first next time).
    pub fn submit(&mut self, fresh: impl IntoIterator<Item = Arc<Submap>>) {
        self.overflow.extend(fresh);
        while let Some(s) = self.overflow.pop_front() {
            match self.tx.try_send(s) {
                Ok(()) => {}
                Err(TrySendError::Full(s)) => {
                    self.overflow.push_front(s);
                    break;
                }
                Err(TrySendError::Disconnected(s)) => {
                    // The thread is gone (it logged why): held in memory and by peers.
                    tracing::warn!(robot = %s.id.robot, seq = s.id.seq, "store writer stopped; sub-map not persisted");
                    self.overflow.clear();
                    break;
                }
            }
        }
    }

    /// Sub-maps waiting beyond the channel.
    pub fn backlog(&self) -> usize {
        self.overflow.len()
    }

    /// Hands over what is still waiting, then waits for the thread to write everything
    /// (blocking: run it under `spawn_blocking`).
    pub fn close(self) {
        let Self {
            tx,
            overflow,
            thread,
        } = self;
        for s in overflow {
            if tx.send(s).is_err() {
                break;
            }
        }
        drop(tx);
        if thread.join().is_err() {
            tracing::error!("the store writer thread panicked; recent sub-maps may not be on disk");
        }
    }
}

fn write_loop(mut store: SubmapStore, rx: &Receiver<Arc<Submap>>, written: &AtomicU64) {
    while let Ok(s) = rx.recv() {
        let result = submaps::to_payload(&s)
            .map_err(|e| e.to_string())
            .and_then(|p| {
                store
                    .put(submaps::key_of(&s), &p)
                    .map_err(|e| e.to_string())
            });
        match result {
            Ok(PutOutcome::Stored) => {
                written.fetch_add(1, Ordering::Relaxed);
            }
            Ok(PutOutcome::AlreadyPresent) => {}
            // Still held in memory and by peers: fetched again after a restart.
            Err(err) => {
                tracing::warn!(robot = %s.id.robot, seq = s.id.seq, %err, "sub-map not persisted");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_writer_thread_stores_everything_submitted_before_close() {
        let dir = tempfile::tempdir().unwrap();
        let (store, restored) = open_and_read(dir.path().to_owned()).unwrap();
        assert!(restored.submaps.is_empty() && restored.lost.is_empty());
        let written = Arc::new(AtomicU64::new(0));
        let mut w = StoreWriter::spawn(store, written.clone()).unwrap();
        let s = meshslam_wire::samples::submap_10k();
        // More than the channel holds, in one go: the rest waits in the overflow.
        let many: Vec<Arc<Submap>> = (0..WRITE_QUEUE as u32 + 10)
            .map(|seq| {
                let mut t = s.clone();
                t.id.seq = seq;
                Arc::new(t)
            })
            .collect();
        w.submit(many);
        w.submit(std::iter::empty());
        w.close();
        assert_eq!(written.load(Ordering::Relaxed), WRITE_QUEUE as u64 + 10);
        let (_, restored) = open_and_read(dir.path().to_owned()).unwrap();
        assert_eq!(restored.submaps.len(), WRITE_QUEUE + 10);
    }
}
