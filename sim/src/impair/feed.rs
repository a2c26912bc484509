//! The radio model's link table as a file: what the simulator says of every pair of active
//! mesh nodes at one tick. `meshslam-sim mission --realtime --links-out FILE` writes it;
//! `meshslam-sim impair-follow` reads it and turns it into kernel impairment of each node's
//! mesh interface ([`super::PairwiseBackend`]), so containers (or real hosts) see the links
//! the radio model computes.
//!
//! Format: one JSON object ([`LinkFeed`], docs/radio.md "Link feed"), replaced atomically
//! (written to a temporary file in the same directory, then renamed over the old one) so a
//! reader never sees half a table. Readers check it strictly ([`LinkFeed::validate`]): an
//! unknown version, an unknown field, a link naming a node not in `nodes`, a pair listed
//! twice or a value out of range is an error naming the file and what is wrong.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::LinkImpairment;

/// The feed format version this build writes and reads.
pub const FEED_VERSION: u32 = 1;

/// Largest feed file read (a 64-node mesh's table is about 250 KiB).
pub const MAX_FEED_BYTES: u64 = 4 << 20;

/// One tick's link table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkFeed {
    pub version: u32,
    /// Incremented by the writer on every write (a reader applies each `seq` once).
    pub seq: u64,
    /// Mission time of the radio tick, ns.
    pub stamp_ns: u64,
    /// The active mesh nodes by name (`robot-N`, `relay-N`, `console-0`).
    pub nodes: Vec<String>,
    /// Every pair of `nodes` once (either order).
    pub links: Vec<FeedLink>,
}

/// One pair's link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedLink {
    pub a: String,
    pub b: String,
    pub up: bool,
    pub rssi_dbm: f64,
    /// Packet loss ratio 0..=1.
    pub loss: f64,
    /// Payload rate, kbit/s (0 when down).
    pub rate_kbps: f64,
    /// One-hop latency, ms.
    pub latency_ms: f64,
}

impl FeedLink {
    /// What to do to this link's traffic.
    pub fn impairment(&self) -> LinkImpairment {
        LinkImpairment {
            delay_ms: self.latency_ms,
            rate_kbps: self.up.then_some(self.rate_kbps),
            loss: self.loss,
            cut: !self.up,
        }
    }
}

/// What can be wrong with a feed file.
#[derive(Debug, thiserror::Error)]
pub enum FeedError {
    #[error("link feed {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("link feed {path}: not a link feed: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("link feed {path}: {what}")]
    Invalid { path: PathBuf, what: String },
}

impl LinkFeed {
    /// Checks what serde cannot: the version, node names, pairs and value ranges.
    ///
    /// # Errors
    /// The first thing wrong, in words.
    pub fn validate(&self) -> Result<(), String> {
        if self.version != FEED_VERSION {
            return Err(format!(
                "version {} (this build reads {FEED_VERSION})",
                self.version
            ));
        }
        let mut names = BTreeSet::new();
        for n in &self.nodes {
            if n.is_empty()
                || n.len() > 64
                || !n.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
            {
                return Err(format!("node name {n:?} is not [A-Za-z0-9-]{{1,64}}"));
            }
            if !names.insert(n.as_str()) {
                return Err(format!("node {n} listed twice"));
            }
        }
        let mut pairs = BTreeSet::new();
        for (i, l) in self.links.iter().enumerate() {
            for end in [&l.a, &l.b] {
                if !names.contains(end.as_str()) {
                    return Err(format!("links[{i}] names {end}, which is not in nodes"));
                }
            }
            if l.a == l.b {
                return Err(format!("links[{i}] joins {} to itself", l.a));
            }
            let key = if l.a < l.b {
                (&l.a, &l.b)
            } else {
                (&l.b, &l.a)
            };
            if !pairs.insert(key) {
                return Err(format!("links[{i}]: {} - {} listed twice", l.a, l.b));
            }
            if !(0.0..=1.0).contains(&l.loss) {
                return Err(format!("links[{i}]: loss {} is not in 0..=1", l.loss));
            }
            if !(l.rate_kbps.is_finite() && l.rate_kbps >= 0.0) {
                return Err(format!("links[{i}]: rate_kbps {} is not >= 0", l.rate_kbps));
            }
            if !(l.latency_ms.is_finite() && l.latency_ms >= 0.0) {
                return Err(format!(
                    "links[{i}]: latency_ms {} is not >= 0",
                    l.latency_ms
                ));
            }
            if !l.rssi_dbm.is_finite() {
                return Err(format!("links[{i}]: rssi_dbm is not finite"));
            }
        }
        Ok(())
    }

    /// Reads and checks a feed file.
    ///
    /// # Errors
    /// A missing or unreadable file, one over [`MAX_FEED_BYTES`], bad JSON or a table that
    /// fails [`Self::validate`], each naming the file.
    pub fn read(path: &Path) -> Result<Self, FeedError> {
        let io = |source| FeedError::Io {
            path: path.to_owned(),
            source,
        };
        let len = std::fs::metadata(path).map_err(io)?.len();
        if len > MAX_FEED_BYTES {
            return Err(FeedError::Invalid {
                path: path.to_owned(),
                what: format!("{len} bytes, more than the {MAX_FEED_BYTES} a feed may have"),
            });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        let feed: Self = serde_json::from_slice(&bytes).map_err(|source| FeedError::Json {
            path: path.to_owned(),
            source,
        })?;
        feed.validate().map_err(|what| FeedError::Invalid {
            path: path.to_owned(),
            what,
        })?;
        Ok(feed)
    }

    /// Writes the feed to `path` atomically: a temporary file in the same directory, then a
    /// rename over `path`. Not fsynced: the feed is replaced every few hundred ms and a
    /// crash loses only a table that is about to be stale anyway.
    ///
    /// # Errors
    /// The directory is not writable, or the disk is full.
    pub fn write_atomic(&self, path: &Path) -> Result<(), FeedError> {
        let io = |source| FeedError::Io {
            path: path.to_owned(),
            source,
        };
        let mut bytes = serde_json::to_vec(self).map_err(|source| FeedError::Json {
            path: path.to_owned(),
            source,
        })?;
        bytes.push(b'\n');
        replace_file(path, &bytes).map_err(io)
    }
}

/// Replaces `path` with `bytes` atomically: a temporary file in the same directory,
/// renamed over `path` (not fsynced; see [`LinkFeed::write_atomic`]).
pub(crate) fn replace_file(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    fn link(a: &str, b: &str, up: bool) -> FeedLink {
        FeedLink {
            a: a.into(),
            b: b.into(),
            up,
            rssi_dbm: -60.0,
            loss: 0.01,
            rate_kbps: if up { 6000.0 } else { 0.0 },
            latency_ms: 2.5,
        }
    }

    fn feed() -> LinkFeed {
        LinkFeed {
            version: FEED_VERSION,
            seq: 3,
            stamp_ns: 1_500_000_000,
            nodes: vec!["robot-1".into(), "robot-2".into(), "console-0".into()],
            links: vec![
                link("robot-1", "robot-2", true),
                link("robot-1", "console-0", false),
                link("robot-2", "console-0", true),
            ],
        }
    }

    #[test]
    fn a_written_feed_reads_back_equal() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("links.json");
        feed().write_atomic(&path).unwrap();
        assert_eq!(LinkFeed::read(&path).unwrap(), feed());
        // Replacing it leaves no temporary file behind.
        let mut next = feed();
        next.seq = 4;
        next.write_atomic(&path).unwrap();
        assert_eq!(LinkFeed::read(&path).unwrap().seq, 4);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn impairment_of_an_up_and_a_down_link() {
        let up = link("a", "b", true).impairment();
        assert!(!up.cut && up.rate_kbps == Some(6000.0) && up.delay_ms == 2.5);
        let down = link("a", "b", false).impairment();
        assert!(down.cut && down.rate_kbps.is_none());
    }

    #[test]
    fn bad_feeds_are_rejected_naming_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("links.json");
        type Mutation = Box<dyn Fn(&mut LinkFeed)>;
        let cases: Vec<(Mutation, &str)> = vec![
            (Box::new(|f| f.version = 9), "version 9"),
            (Box::new(|f| f.links[0].b = "robot-7".into()), "robot-7"),
            (Box::new(|f| f.links[0].b = "robot-1".into()), "itself"),
            (
                Box::new(|f| f.links[2] = link("robot-2", "robot-1", true)),
                "twice",
            ),
            (Box::new(|f| f.links[1].loss = 1.5), "loss 1.5"),
            (Box::new(|f| f.links[1].latency_ms = -1.0), "latency_ms"),
            (Box::new(|f| f.nodes[1] = "robot 2".into()), "node name"),
            (Box::new(|f| f.nodes.push("robot-1".into())), "listed twice"),
        ];
        for (mutate, expect) in cases {
            let mut f = feed();
            mutate(&mut f);
            f.write_atomic(&path).unwrap();
            let err = LinkFeed::read(&path).unwrap_err().to_string();
            assert!(
                err.contains(expect) && err.contains("links.json"),
                "{expect}: {err}"
            );
        }
        std::fs::write(&path, b"{\"version\":1,\"seq\":0}").unwrap();
        let err = LinkFeed::read(&path).unwrap_err().to_string();
        assert!(err.contains("not a link feed"), "{err}");
        std::fs::write(&path, b"[1, 2").unwrap();
        assert!(LinkFeed::read(&path).is_err());
        let err = LinkFeed::read(&dir.path().join("missing.json"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing.json"), "{err}");
        let mut extra = serde_json::to_value(feed()).unwrap();
        extra["surprise"] = serde_json::json!(1);
        std::fs::write(&path, extra.to_string()).unwrap();
        let err = LinkFeed::read(&path).unwrap_err().to_string();
        assert!(err.contains("surprise"), "{err}");
    }
}
