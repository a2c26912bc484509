//! `--record FILE.mcap`: the mesh traffic the console receives, in MCAP; and reading such a
//! file back for `meshslam-console replay`.
//!
//! One MCAP channel per key expression (the topic is the Zenoh key, e.g.
//! `meshslam/sar/robot/1/scan`). Data samples are stored exactly as they crossed the mesh:
//! the wire crate's postcard `Envelope<P>` bytes, with message encoding
//! [`MESSAGE_ENCODING`] and a schema per message kind (name `meshslam.wire.<Kind>`,
//! encoding [`SCHEMA_ENCODING`], data a one-line description naming the protocol version).
//! Raw bytes rather than a re-encoding because replay must go through the same strict
//! decoder as live traffic (a recording is evidence: malformed samples are kept too), and
//! postcard is what the wire protocol is; standard MCAP tools (`mcap info`, the Python
//! `mcap` reader, Foxglove) read the container, list channels, schemas, counts and times,
//! but cannot decode postcard payloads (Foxglove users get decoded data from the live
//! WebSocket bridge instead). Liveliness changes go on their key too, as JSON
//! `{"alive": bool}` with a JSON Schema, which every tool decodes.
//!
//! Chunks are not compressed (the `mcap` crate's lz4/zstd are C builds; postcard is compact
//! already). The writer runs on its own thread behind a bounded queue; a full queue drops
//! and counts (ERROR, rate limited). The summary is written when the console stops cleanly;
//! a killed console leaves a file without its summary and last chunk, which replay refuses.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use meshslam_wire::PROTOCOL_VERSION;
use meshslam_wire::keys;
use serde::{Deserialize, Serialize};
use tokio::sync::mpsc;
use tracing::{error, info};

use crate::error::ConsoleError;
use crate::mesh::Inbound;

/// Message encoding of data channels: the wire crate's postcard envelope, unchanged.
pub const MESSAGE_ENCODING: &str = "x-meshslam-postcard";
/// Schema encoding of data channels: the schema names the wire type (crates/wire).
pub const SCHEMA_ENCODING: &str = "x-meshslam-wire";
/// The MCAP profile of console recordings.
pub const PROFILE: &str = "meshslam";
/// Samples queued for the writer thread before new ones are dropped.
const QUEUE: usize = 4096;
/// Target uncompressed chunk size: small, so a crash loses little.
const CHUNK_BYTES: u64 = 256 * 1024;

const ALIVE_SCHEMA: &str =
    r#"{"type":"object","properties":{"alive":{"type":"boolean"}},"required":["alive"]}"#;

#[derive(Debug, Serialize, Deserialize)]
struct AliveJson {
    alive: bool,
}

/// Counters of one recording.
#[derive(Debug, Default)]
pub struct RecordCounters {
    pub written: AtomicU64,
    pub dropped_queue_full: AtomicU64,
}

/// The recording side of the ingest task.
#[derive(Debug)]
pub struct Recorder {
    path: PathBuf,
    tx: Option<mpsc::Sender<(u64, Inbound)>>,
    thread: Option<std::thread::JoinHandle<Result<(), ConsoleError>>>,
    pub counters: Arc<RecordCounters>,
    last_error_ns: u64,
}

fn record_error(path: &Path, err: impl std::fmt::Display) -> ConsoleError {
    ConsoleError::Record {
        path: path.to_owned(),
        reason: err.to_string(),
    }
}

impl Recorder {
    /// Creates `path` (truncating it) and starts the writer thread. `metadata` goes into
    /// the file's `meshslam` metadata record (mission, console id, ...).
    pub fn create(
        path: &Path,
        mut metadata: BTreeMap<String, String>,
    ) -> Result<Self, ConsoleError> {
        let file = File::create(path).map_err(|e| record_error(path, e))?;
        let options = mcap::WriteOptions::new()
            .compression(None)
            .profile(PROFILE)
            .chunk_size(Some(CHUNK_BYTES));
        let mut writer = options
            .create(BufWriter::new(file))
            .map_err(|e| record_error(path, e))?;
        metadata.insert("wire_protocol".to_owned(), PROTOCOL_VERSION.to_string());
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "meshslam".to_owned(),
                metadata,
            })
            .map_err(|e| record_error(path, e))?;
        let (tx, rx) = mpsc::channel(QUEUE);
        let counters = Arc::new(RecordCounters::default());
        let thread_path = path.to_owned();
        let thread_counters = counters.clone();
        let thread = std::thread::Builder::new()
            .name("console-record".to_owned())
            .spawn(move || write_loop(writer, rx, &thread_path, &thread_counters))
            .map_err(|e| record_error(path, e))?;
        info!(path = %path.display(), "recording the mesh traffic to MCAP");
        Ok(Self {
            path: path.to_owned(),
            tx: Some(tx),
            thread: Some(thread),
            counters,
            last_error_ns: 0,
        })
    }

    /// Queues one sample received at `log_time_ns`; a full queue drops it (counted).
    pub fn record(&mut self, inbound: &Inbound, log_time_ns: u64) {
        let Some(tx) = &self.tx else {
            return;
        };
        if tx.try_send((log_time_ns, inbound.clone())).is_err() {
            let dropped = self
                .counters
                .dropped_queue_full
                .fetch_add(1, Ordering::Relaxed)
                + 1;
            if log_time_ns.saturating_sub(self.last_error_ns) >= 1_000_000_000 {
                self.last_error_ns = log_time_ns;
                error!(path = %self.path.display(), dropped, "recording queue full: samples not recorded");
            }
        }
    }

    /// Writes what is queued, then the MCAP summary and footer, and closes the file.
    pub async fn finish(mut self) -> Result<(), ConsoleError> {
        drop(self.tx.take());
        let Some(thread) = self.thread.take() else {
            return Ok(());
        };
        let path = self.path.clone();
        let joined = tokio::task::spawn_blocking(move || thread.join())
            .await
            .map_err(|e| record_error(&path, e))?;
        let result = joined.map_err(|_| record_error(&path, "the writer thread panicked"))?;
        if result.is_ok() {
            info!(
                path = %path.display(),
                messages = self.counters.written.load(Ordering::Relaxed),
                dropped = self.counters.dropped_queue_full.load(Ordering::Relaxed),
                "recording finished"
            );
        }
        result
    }
}

/// The MCAP schema name for a key's message kind (`None`: not a data key we know).
fn schema_name(key: &str) -> Option<String> {
    keys::parse(key)
        .ok()
        .and_then(|k| k.kind())
        .map(|kind| format!("meshslam.wire.{kind:?}"))
}

fn write_loop(
    mut writer: mcap::Writer<BufWriter<File>>,
    mut rx: mpsc::Receiver<(u64, Inbound)>,
    path: &Path,
    counters: &RecordCounters,
) -> Result<(), ConsoleError> {
    let mut channels: HashMap<String, u16> = HashMap::new();
    let mut schemas: HashMap<String, u16> = HashMap::new();
    let mut sequence = 0u32;
    while let Some((log_time, inbound)) = rx.blocking_recv() {
        let (key, data, is_alive) = match &inbound {
            Inbound::Data { key, bytes } => (key, bytes.clone(), false),
            Inbound::Alive { key, alive } => {
                let json = serde_json::to_vec(&AliveJson { alive: *alive })
                    .map_err(|e| record_error(path, e))?;
                (key, json, true)
            }
        };
        let channel_id = match channels.get(key) {
            Some(&id) => id,
            None => {
                let (schema_name, encoding, schema_data, message_encoding) = if is_alive {
                    (
                        "meshslam.Liveliness".to_owned(),
                        "jsonschema",
                        ALIVE_SCHEMA.as_bytes().to_vec(),
                        "json",
                    )
                } else {
                    let name = schema_name(key).unwrap_or_else(|| "meshslam.wire.Unknown".into());
                    let data = format!(
                        "{name}: postcard-encoded meshslam_wire::Envelope, wire protocol version {PROTOCOL_VERSION} (crates/wire, docs/wire.md)"
                    );
                    (name, SCHEMA_ENCODING, data.into_bytes(), MESSAGE_ENCODING)
                };
                let schema_id = match schemas.get(&schema_name) {
                    Some(&id) => id,
                    None => {
                        let id = writer
                            .add_schema(&schema_name, encoding, &schema_data)
                            .map_err(|e| record_error(path, e))?;
                        schemas.insert(schema_name, id);
                        id
                    }
                };
                let id = writer
                    .add_channel(schema_id, key, message_encoding, &BTreeMap::new())
                    .map_err(|e| record_error(path, e))?;
                channels.insert(key.clone(), id);
                id
            }
        };
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time: log_time,
                },
                &data,
            )
            .map_err(|e| record_error(path, e))?;
        sequence = sequence.wrapping_add(1);
        counters.written.fetch_add(1, Ordering::Relaxed);
    }
    writer.finish().map_err(|e| record_error(path, e))?;
    Ok(())
}

/// A recording read back: the samples in log-time order.
#[derive(Debug)]
pub struct Recording {
    pub path: PathBuf,
    /// (log time ns, sample).
    pub samples: Vec<(u64, Inbound)>,
    /// Messages on channels that are not the console's (other tools' data), skipped.
    pub skipped_foreign: usize,
}

impl Recording {
    /// Reads `path`: every message of the console's channels, in log-time order. A file
    /// that is not MCAP, is truncated or corrupt, or holds no console channel is an error
    /// naming the file.
    pub fn read(path: &Path) -> Result<Self, ConsoleError> {
        let replay_error = |reason: String| ConsoleError::Replay {
            path: path.to_owned(),
            reason,
        };
        let bytes = std::fs::read(path).map_err(|e| replay_error(e.to_string()))?;
        let stream = mcap::MessageStream::new(&bytes)
            .map_err(|e| replay_error(format!("not a readable MCAP file: {e}")))?;
        let mut samples = Vec::new();
        let mut skipped_foreign = 0usize;
        for (index, message) in stream.enumerate() {
            let message = message.map_err(|e| {
                replay_error(format!(
                    "corrupt or truncated MCAP after {index} messages: {e}"
                ))
            })?;
            let channel = &message.channel;
            let key = channel.topic.clone();
            let inbound = match channel.message_encoding.as_str() {
                MESSAGE_ENCODING => Inbound::Data {
                    key,
                    bytes: message.data.into_owned(),
                },
                "json" if keys::parse_alive(&key).is_ok() => {
                    let alive: AliveJson = serde_json::from_slice(&message.data).map_err(|e| {
                        replay_error(format!(
                            "liveliness message on {key} is not {{\"alive\": bool}}: {e}"
                        ))
                    })?;
                    Inbound::Alive {
                        key,
                        alive: alive.alive,
                    }
                }
                _ => {
                    skipped_foreign += 1;
                    continue;
                }
            };
            samples.push((message.log_time, inbound));
        }
        if samples.is_empty() {
            return Err(replay_error(format!(
                "no meshslam console channels in it ({skipped_foreign} other messages); was it written by `meshslam-console --record`?"
            )));
        }
        samples.sort_by_key(|(t, _)| *t);
        Ok(Self {
            path: path.to_owned(),
            samples,
            skipped_foreign,
        })
    }

    /// First and last log time (ns).
    pub fn time_range_ns(&self) -> (u64, u64) {
        let first = self.samples.first().map_or(0, |s| s.0);
        let last = self.samples.last().map_or(0, |s| s.0);
        (first, last)
    }
}
