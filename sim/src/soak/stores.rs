//! Each robot's on-disk sub-map store, as the agent has it (`store_dir`): the soak opens
//! one [`SubmapStore`] per robot in a folder of its own, plugs its reader into the robot's
//! core as the replication archive (so held sub-maps leave memory once stored, at most
//! `cache_bytes` of them kept), and after every tick writes what each core newly holds,
//! synchronously (the agent's writer thread does it in the background), so a lockstep run
//! evicts and reloads the same sub-maps every time.
//!
//! At the end [`Stores::verify`] reads every held sub-map back (from memory or the store)
//! and checks it against its content hash: nothing evicted may be lost.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use meshslam_agent::store::{PutOutcome, SubmapStore, submaps};
use serde::Serialize;

use crate::mission::engine::Engine;

/// What the stores did, over all robots.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct StoreTally {
    /// Most bytes of held sub-maps' bodies one robot may keep in memory.
    pub cache_bytes: u64,
    /// Entries written.
    pub stored: u64,
    /// Payload bytes written.
    pub stored_bytes: u64,
    /// Writes that failed (the sub-map then stays in memory).
    pub write_failures: u64,
    /// Bodies evicted from memory, read back to serve a peer, and archived sub-maps lost
    /// to a damaged entry (replication's counters, summed).
    pub evicted: u64,
    pub reloaded: u64,
    pub archive_lost: u64,
    /// Held sub-maps read back at the end (memory or store) and those that failed.
    pub verified: u64,
    pub unreadable: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct Stores {
    /// The folder when the soak made a temporary one (removed at the end).
    _temp: Option<tempfile::TempDir>,
    root: PathBuf,
    stores: Vec<Option<SubmapStore>>,
    tally: StoreTally,
}

impl Stores {
    /// Opens a store per robot under `dir` (a temporary folder when `None`) and hands each
    /// robot's core its reader.
    pub fn open(dir: Option<&Path>, cache_bytes: u64, engine: &mut Engine) -> anyhow::Result<Self> {
        let (temp, root) = match dir {
            Some(d) => (None, d.to_owned()),
            None => {
                let t = tempfile::Builder::new()
                    .prefix("meshslam-soak-stores")
                    .tempdir()
                    .context("temporary folder for the robots' stores")?;
                let root = t.path().to_owned();
                (Some(t), root)
            }
        };
        let mut stores = Vec::with_capacity(engine.robots.len());
        for r in &mut engine.robots {
            let dir = root.join(format!("robot-{}", r.id.0));
            let (store, report) = SubmapStore::open(&dir)
                .with_context(|| format!("open the store in {}", dir.display()))?;
            anyhow::ensure!(
                report.entries == 0,
                "{} already holds {} sub-maps: the soak needs empty stores",
                dir.display(),
                report.entries
            );
            if let Some(node) = r.node.as_mut() {
                node.set_submap_archive(Arc::new(store.reader()), cache_bytes);
            }
            stores.push(Some(store));
        }
        Ok(Self {
            _temp: temp,
            root,
            stores,
            tally: StoreTally {
                cache_bytes,
                ..StoreTally::default()
            },
        })
    }

    /// Where the stores are.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Writes what each robot's core newly holds (after a tick).
    pub fn persist(&mut self, engine: &mut Engine) {
        for (r, store) in engine.robots.iter_mut().zip(&mut self.stores) {
            let (Some(node), Some(store)) = (r.node.as_mut(), store.as_mut()) else {
                continue;
            };
            for s in node.take_new_submaps() {
                let written = submaps::to_payload(&s)
                    .map_err(anyhow::Error::from)
                    .and_then(|p| {
                        let n = p.len() as u64;
                        Ok((store.put(submaps::key_of(&s), &p)?, n))
                    });
                match written {
                    Ok((PutOutcome::Stored, n)) => {
                        self.tally.stored += 1;
                        self.tally.stored_bytes += n;
                    }
                    Ok((PutOutcome::AlreadyPresent, _)) => {}
                    Err(err) => {
                        self.tally.write_failures += 1;
                        tracing::warn!(robot = %s.id.robot, seq = s.id.seq, %err, "sub-map not persisted; kept in memory");
                    }
                }
            }
        }
    }

    /// Reads every held sub-map back and sums replication's counters (the end of the run).
    pub fn verify(mut self, engine: &Engine) -> StoreTally {
        for node in engine.robots.iter().filter_map(|r| r.node.as_ref()) {
            let rep = node.replication();
            let c = rep.counters();
            self.tally.evicted += c.evicted;
            self.tally.reloaded += c.reloaded;
            self.tally.archive_lost += c.archive_lost;
            for (id, held) in rep.held() {
                match held.decode() {
                    Ok(s) if s.content_hash() == held.content_hash() => self.tally.verified += 1,
                    Ok(_) | Err(_) => {
                        self.tally.unreadable += 1;
                        tracing::error!(robot = %id.robot, seq = id.seq, "a held sub-map cannot be read back");
                    }
                }
            }
        }
        self.tally
    }
}
