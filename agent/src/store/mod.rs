//! The agent's on-disk sub-map store: what this agent produced and what it received.
//!
//! Layout under the store's root:
//! - `objects/<sha256 hex>.smap`: one file per sub-map, content-addressed (the name is the
//!   payload's SHA-256), format in [`format`] (header with robot and index, payload,
//!   checksum trailer);
//! - `tmp/`: files being written; a write goes to a fresh temp file, is fsynced, renamed
//!   into `objects/` (atomic on POSIX file systems) and the directory is fsynced, so a
//!   SIGKILL or power cut leaves either the whole entry or only a temp file;
//! - `quarantine/`: entries that failed their checksum, kept for inspection.
//!
//! [`SubmapStore::open`] removes leftover temp files and rebuilds the index from
//! `objects/`, verifying every entry; a corrupt one is reported, moved to `quarantine/` and
//! listed by [`SubmapStore::missing`] (its hash, and its key when the header is readable),
//! so anti-entropy fetches it again from a peer; storing it again clears the listing.
//! Reads verify the checksum again. Payloads are opaque bytes (the encoded sub-map).
//! Nothing here is async: the agent runs the store through [`service`] (opened under
//! `spawn_blocking`, written by a dedicated thread). The index is shared with
//! [`reader::StoreReader`]s, so the node (and the merge thread) read entries back while the
//! writer thread owns the store: replication keeps only a bounded cache of sub-maps in
//! memory and reads the rest from here ([`archive`]).

pub mod archive;
pub mod format;
pub mod reader;
pub mod service;
pub mod submaps;

#[cfg(test)]
mod tests;

pub use format::{EntryKey, content_hash, hex};

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

pub use reader::StoreReader;

/// The index, shared by the store and its readers (key -> payload hash).
pub(crate) type SharedIndex = Arc<RwLock<BTreeMap<EntryKey, [u8; 32]>>>;

/// The index for reading (a panic elsewhere while holding it leaves it usable: every
/// update is one insert or remove).
pub(crate) fn read_index(index: &SharedIndex) -> RwLockReadGuard<'_, BTreeMap<EntryKey, [u8; 32]>> {
    index.read().unwrap_or_else(PoisonError::into_inner)
}

pub(crate) fn write_index(
    index: &SharedIndex,
) -> RwLockWriteGuard<'_, BTreeMap<EntryKey, [u8; 32]>> {
    index.write().unwrap_or_else(PoisonError::into_inner)
}

/// Errors of the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "sub-map robot {} index {} is already stored with content {existing}, refusing {new} (sub-maps are immutable)",
        key.robot,
        key.index
    )]
    Conflict {
        key: EntryKey,
        existing: String,
        new: String,
    },
    #[error("{path}: corrupt entry ({reason}); quarantined, listed as missing")]
    Corrupt { path: PathBuf, reason: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_owned(),
        source,
    }
}

/// An entry found damaged (at open or on read).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Quarantined {
    /// Where the file went (inside `quarantine/`).
    pub file: PathBuf,
    /// The content hash its name claimed (what to fetch again), when the name was valid.
    pub hash: Option<[u8; 32]>,
    /// The sub-map its header claims, when the header is readable. A claim only: the
    /// damage may be in the header itself.
    pub key: Option<EntryKey>,
    pub reason: String,
}

/// What [`SubmapStore::open`] found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OpenReport {
    pub entries: usize,
    pub quarantined: Vec<Quarantined>,
    /// Incomplete writes (temp files) removed.
    pub temp_files_removed: usize,
}

/// A sub-map the store lost and must get again from a peer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct MissingEntry {
    pub hash: [u8; 32],
    pub key: Option<EntryKey>,
}

/// Result of [`SubmapStore::put`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PutOutcome {
    Stored,
    AlreadyPresent,
}

/// The store (see the module docs).
#[derive(Debug)]
pub struct SubmapStore {
    root: PathBuf,
    index: SharedIndex,
    missing: BTreeMap<[u8; 32], Option<EntryKey>>,
    temp_counter: u64,
}

impl SubmapStore {
    /// Opens (creating if needed) the store at `root` and rebuilds its index.
    pub fn open(root: impl Into<PathBuf>) -> Result<(Self, OpenReport), StoreError> {
        let root = root.into();
        for sub in ["objects", "tmp", "quarantine"] {
            let d = root.join(sub);
            fs::create_dir_all(&d).map_err(io(&d))?;
        }
        let mut store = Self {
            root,
            index: SharedIndex::default(),
            missing: BTreeMap::new(),
            temp_counter: 0,
        };
        let mut report = OpenReport::default();
        let tmp = store.root.join("tmp");
        for path in sorted_files(&tmp)? {
            fs::remove_file(&path).map_err(io(&path))?;
            report.temp_files_removed += 1;
        }
        let objects = store.root.join("objects");
        for path in sorted_files(&objects)? {
            let stem = path
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_suffix(".smap"))
                .unwrap_or("");
            let named = format::parse_hex(stem);
            // An unreadable file is one bad entry, not a store that cannot open.
            let bytes = match fs::read(&path) {
                Ok(b) => b,
                Err(e) => {
                    let q = store.quarantine(&path, named, None, format!("unreadable: {e}"));
                    report.quarantined.push(q);
                    continue;
                }
            };
            // Err: (reason, hash to fetch again; none for a conflicting second content).
            let verdict: Result<(EntryKey, [u8; 32]), Rejected> = match named {
                None => Err(("file name is not <sha256 hex>.smap".to_owned(), None)),
                Some(named) => match format::decode(&bytes, &named) {
                    Err(e) => Err((e.to_string(), Some(named))),
                    Ok((key, _)) => match read_index(&store.index).get(&key).copied() {
                        Some(existing) if existing != named => Err((
                            format!(
                                "a second content for robot {} index {} (kept {})",
                                key.robot,
                                key.index,
                                hex(&existing)
                            ),
                            None,
                        )),
                        _ => Ok((key, named)),
                    },
                },
            };
            match verdict {
                Ok((key, named)) => {
                    write_index(&store.index).insert(key, named);
                }
                Err((reason, refetch)) => {
                    let q = store.quarantine(&path, refetch, format::peek_key(&bytes), reason);
                    report.quarantined.push(q);
                }
            }
        }
        report.entries = read_index(&store.index).len();
        store.sync_dir(&objects)?;
        Ok((store, report))
    }

    /// The root folder.
    #[must_use]
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Every stored sub-map and its content hash (what anti-entropy exchanges), now.
    #[must_use]
    pub fn index(&self) -> BTreeMap<EntryKey, [u8; 32]> {
        read_index(&self.index).clone()
    }

    /// A reader of this store's entries for other threads (sees every entry stored later).
    #[must_use]
    pub fn reader(&self) -> StoreReader {
        StoreReader::new(self.root.clone(), Arc::clone(&self.index))
    }

    /// Entries lost to corruption, to be fetched again.
    #[must_use]
    pub fn missing(&self) -> Vec<MissingEntry> {
        self.missing
            .iter()
            .map(|(hash, key)| MissingEntry {
                hash: *hash,
                key: *key,
            })
            .collect()
    }

    /// Stores a sub-map durably (temp file, fsync, atomic rename, directory fsync).
    /// The same content again is a no-op; other content under a stored key is an error.
    pub fn put(&mut self, key: EntryKey, payload: &[u8]) -> Result<PutOutcome, StoreError> {
        let hash = content_hash(payload);
        if let Some(existing) = read_index(&self.index).get(&key) {
            if *existing == hash {
                return Ok(PutOutcome::AlreadyPresent);
            }
            return Err(StoreError::Conflict {
                key,
                existing: hex(existing),
                new: hex(&hash),
            });
        }
        let name = format!("{}.smap", hex(&hash));
        self.temp_counter += 1;
        let tmp = self.root.join("tmp").join(format!(
            "{}.{}.{}.tmp",
            hex(&hash),
            std::process::id(),
            self.temp_counter
        ));
        let bytes = format::encode(key, payload, &hash);
        {
            let mut f = File::create(&tmp).map_err(io(&tmp))?;
            f.write_all(&bytes).map_err(io(&tmp))?;
            f.sync_all().map_err(io(&tmp))?;
        }
        let objects = self.root.join("objects");
        let dest = objects.join(name);
        fs::rename(&tmp, &dest).map_err(io(&dest))?;
        self.sync_dir(&objects)?;
        write_index(&self.index).insert(key, hash);
        self.missing.remove(&hash);
        Ok(PutOutcome::Stored)
    }

    /// Reads and verifies a sub-map. A corrupt file is quarantined, listed as missing, and
    /// reported as [`StoreError::Corrupt`].
    pub fn get(&mut self, key: EntryKey) -> Result<Option<Vec<u8>>, StoreError> {
        let Some(hash) = read_index(&self.index).get(&key).copied() else {
            return Ok(None);
        };
        let path = self.object_path(&hash);
        let bytes = match fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                write_index(&self.index).remove(&key);
                self.missing.insert(hash, Some(key));
                tracing::warn!(path = %path.display(), "store entry vanished; listed as missing");
                return Err(StoreError::Corrupt {
                    path,
                    reason: "file vanished".to_owned(),
                });
            }
            Err(e) => return Err(StoreError::Io { path, source: e }),
        };
        match format::decode(&bytes, &hash) {
            Ok((stored_key, payload)) if stored_key == key => Ok(Some(payload)),
            Ok((stored_key, _)) => {
                let reason = format!(
                    "header says robot {} index {}",
                    stored_key.robot, stored_key.index
                );
                write_index(&self.index).remove(&key);
                let q = self.quarantine(&path, Some(hash), Some(key), reason.clone());
                Err(StoreError::Corrupt {
                    path: q.file,
                    reason,
                })
            }
            Err(e) => {
                write_index(&self.index).remove(&key);
                let q = self.quarantine(&path, Some(hash), Some(key), e.to_string());
                Err(StoreError::Corrupt {
                    path: q.file,
                    reason: e.to_string(),
                })
            }
        }
    }

    fn object_path(&self, hash: &[u8; 32]) -> PathBuf {
        self.root
            .join("objects")
            .join(format!("{}.smap", hex(hash)))
    }

    /// Moves a damaged entry aside (never deletes it) and lists its hash as missing. When
    /// even the move fails the file stays where it is, unindexed (a later store of the same
    /// content replaces it), and the reason says so.
    fn quarantine(
        &mut self,
        path: &Path,
        hash: Option<[u8; 32]>,
        key: Option<EntryKey>,
        mut reason: String,
    ) -> Quarantined {
        let file = quarantine_file(&self.root, path, &mut reason);
        if let Some(h) = hash {
            self.missing.insert(h, key);
        }
        tracing::warn!(
            file = %file.display(),
            reason = %reason,
            robot = key.map(|k| k.robot),
            index = key.map(|k| k.index),
            "corrupt sub-map store entry quarantined; it will be fetched again from a peer"
        );
        Quarantined {
            file,
            hash,
            key,
            reason,
        }
    }

    fn sync_dir(&self, dir: &Path) -> Result<(), StoreError> {
        sync_dir(dir)
    }
}

fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(io(dir))
}

/// Moves a damaged entry into `quarantine/` (never deletes it) and returns where it is;
/// when even the move fails the file stays where it is and `reason` says so.
pub(crate) fn quarantine_file(root: &Path, path: &Path, reason: &mut String) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "entry".into(), |n| n.to_string_lossy().into_owned());
    let qdir = root.join("quarantine");
    let mut dest = qdir.join(&name);
    let mut n = 1u32;
    while dest.exists() {
        dest = qdir.join(format!("{name}.{n}"));
        n += 1;
    }
    match fs::rename(path, &dest) {
        Ok(()) => {
            if let Err(e) = sync_dir(&qdir) {
                tracing::warn!(%e, "quarantine folder not synced");
            }
            dest
        }
        Err(e) => {
            *reason = format!("{reason}; could not be moved to quarantine ({e}), left in place");
            path.to_owned()
        }
    }
}

/// Why an entry was refused at open: the reason, and the hash to fetch again (none for a
/// conflicting second content).
type Rejected = (String, Option<[u8; 32]>);

/// Regular files of a folder, sorted by name (deterministic index rebuild).
fn sorted_files(dir: &Path) -> Result<Vec<PathBuf>, StoreError> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(io(dir))? {
        let entry = entry.map_err(io(dir))?;
        let path = entry.path();
        if entry.file_type().map_err(io(&path))?.is_file() {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}
