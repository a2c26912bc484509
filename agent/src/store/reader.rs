//! Reading store entries from other threads while the writer thread owns the
//! [`SubmapStore`](super::SubmapStore): a [`StoreReader`] shares its index (so it sees
//! every entry as soon as it is durable) and reads files by their content-addressed
//! name, verifying the checksum like [`SubmapStore::get`](super::SubmapStore::get). A
//! damaged entry is quarantined, dropped from the shared index (so storing the sub-map
//! again writes it again) and remembered for [`StoreReader::take_damaged`].

use std::fs;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

use super::{
    EntryKey, SharedIndex, StoreError, format, hex, quarantine_file, read_index, write_index,
};

/// See the module docs.
#[derive(Debug, Clone)]
pub struct StoreReader {
    root: PathBuf,
    index: SharedIndex,
    damaged: Arc<Mutex<Vec<EntryKey>>>,
}

impl StoreReader {
    pub(super) fn new(root: PathBuf, index: SharedIndex) -> Self {
        Self {
            root,
            index,
            damaged: Arc::default(),
        }
    }

    /// Whether `key` is stored (durably: the index lists an entry once it is renamed into
    /// place and the folder synced).
    #[must_use]
    pub fn contains(&self, key: EntryKey) -> bool {
        read_index(&self.index).contains_key(&key)
    }

    /// Reads and verifies an entry's payload; `None` when it is not stored. A damaged
    /// entry is quarantined and reported as [`StoreError::Corrupt`].
    pub fn get(&self, key: EntryKey) -> Result<Option<Vec<u8>>, StoreError> {
        let Some(hash) = read_index(&self.index).get(&key).copied() else {
            return Ok(None);
        };
        let path = self
            .root
            .join("objects")
            .join(format!("{}.smap", hex(&hash)));
        let mut reason = match fs::read(&path) {
            Ok(bytes) => match format::decode(&bytes, &hash) {
                Ok((stored, payload)) if stored == key => return Ok(Some(payload)),
                Ok((stored, _)) => {
                    format!("header says robot {} index {}", stored.robot, stored.index)
                }
                Err(e) => e.to_string(),
            },
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => "file vanished".to_owned(),
            Err(source) => return Err(StoreError::Io { path, source }),
        };
        {
            let mut index = write_index(&self.index);
            if index.get(&key) == Some(&hash) {
                index.remove(&key);
            }
        }
        let file = if path.exists() {
            quarantine_file(&self.root, &path, &mut reason)
        } else {
            path
        };
        self.damaged
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(key);
        tracing::warn!(file = %file.display(), %reason, robot = key.robot, index = key.index, "corrupt sub-map store entry quarantined; it will be fetched again from a peer");
        Err(StoreError::Corrupt { path: file, reason })
    }

    /// Entries [`Self::get`] found damaged since the last call.
    pub fn take_damaged(&self) -> Vec<EntryKey> {
        std::mem::take(&mut *self.damaged.lock().unwrap_or_else(PoisonError::into_inner))
    }
}
