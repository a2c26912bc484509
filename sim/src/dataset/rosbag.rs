//! ROS 1 bag (v2.0, chunks uncompressed, BZ2 or LZ4) reader for the benchmark bags:
//! `sensor_msgs/LaserScan`, `nav_msgs/Odometry` and `tf2_msgs/TFMessage` on `/tf_static`
//! (for the laser mounting). The container is parsed by the `rosbag` crate; the messages by
//! [`super::ros1`].
//!
//! Ordering: each topic's messages are put in `header.seq` order (the intel bag's seq is the
//! original log order) and stamps that run backwards in that order are counted
//! ([`LogMeta::out_of_order_stamps`]); then, per [`super::EventOrder`], events are merged by
//! their stamps, or kept in seq order with repaired stamps.

use std::collections::HashMap;
use std::path::Path;

use ::rosbag::{ChunkRecord, MessageRecord, RosBag};
use meshslam_slam::{LaserScanInput, OdometryInput, Pose2};

use super::log::{self, LogFormat, LogMeta, SensorLog};
use super::ros1::{self, Transform};
use super::{DatasetError, ReadOptions};

const LASER_SCAN: &str = "sensor_msgs/LaserScan";
const ODOMETRY: &str = "nav_msgs/Odometry";
const TF_MESSAGE: &str = "tf2_msgs/TFMessage";

struct Conn {
    topic: String,
    tp: String,
}

/// Everything decoded from the bag, before ordering.
#[derive(Default)]
struct Raw {
    scans: Vec<(u32, ros1::LaserScan)>,
    odoms: Vec<(u32, ros1::Odometry)>,
    static_tfs: Vec<Transform>,
    odom_child_frames: Vec<String>,
}

/// Reads a ROS 1 bag.
///
/// # Errors
/// When the file is not a v2.0 bag, a record cannot be parsed or decompressed, or a message
/// cannot be decoded (unless `skip_malformed`, then counted in the metadata).
pub fn read_bag(path: &Path, options: ReadOptions) -> Result<SensorLog, DatasetError> {
    check_bag_header(path)?;
    let bag = RosBag::new(path).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut meta = LogMeta::new(path.to_owned(), LogFormat::RosBag);
    let mut conns: HashMap<u32, Conn> = HashMap::new();
    let mut raw = Raw::default();
    let fail = |location: String, what: String| DatasetError::Record {
        path: path.to_owned(),
        location,
        what,
    };

    for (chunk_no, record) in bag.chunk_records().enumerate() {
        let location = format!("chunk record {chunk_no}");
        let chunk = match record {
            Ok(ChunkRecord::Chunk(chunk)) => chunk,
            Ok(ChunkRecord::IndexData(_)) => continue,
            // A broken chunk record leaves the record stream unusable: no resync possible.
            Err(e) => return Err(fail(location, e.to_string())),
        };
        for (msg_no, msg) in chunk.messages().enumerate() {
            let location = format!("chunk record {chunk_no} message {msg_no}");
            let msg = match msg {
                Ok(m) => m,
                Err(e) => {
                    if options.skip_malformed {
                        meta.record_skip(location, e.to_string());
                        // The rest of this chunk cannot be framed any more.
                        break;
                    }
                    return Err(fail(location, e.to_string()));
                }
            };
            match msg {
                MessageRecord::Connection(c) => {
                    conns.insert(
                        c.id,
                        Conn {
                            topic: c.topic.to_owned(),
                            tp: c.tp.to_owned(),
                        },
                    );
                }
                MessageRecord::MessageData(m) => {
                    let Some(conn) = conns.get(&m.conn_id) else {
                        let what = format!(
                            "message on connection {} before its connection record",
                            m.conn_id
                        );
                        if options.skip_malformed {
                            meta.record_skip(location, what);
                            continue;
                        }
                        return Err(fail(location, what));
                    };
                    if let Err(e) = decode_into(&mut raw, conn, m.data) {
                        let what = format!("topic {}: {e}", conn.topic);
                        if options.skip_malformed {
                            meta.record_skip(location, what);
                        } else {
                            return Err(fail(location, what));
                        }
                    } else if !matches!(conn.tp.as_str(), LASER_SCAN | ODOMETRY | TF_MESSAGE) {
                        meta.ignored_records += 1;
                    }
                }
            }
        }
    }
    assemble(raw, meta, path, options.order)
}

/// Reads the bag header record and checks that the index section it points to lies inside
/// the file. The `rosbag` crate slices the memory map with that offset unchecked, so a
/// truncated bag (a recording cut short) would panic there instead of giving an error.
fn check_bag_header(path: &Path) -> Result<(), DatasetError> {
    use std::io::Read;
    let bad = |what: String| DatasetError::File {
        path: path.to_owned(),
        what,
    };
    let io = |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    };
    let file_len = std::fs::metadata(path).map_err(io)?.len();
    let mut head = Vec::with_capacity(4096);
    std::fs::File::open(path)
        .map_err(io)?
        .take(4096)
        .read_to_end(&mut head)
        .map_err(io)?;
    let magic = b"#ROSBAG V2.0\n";
    if !head.starts_with(magic) {
        return Err(bad("not a ROS bag version 2.0 (bad magic line)".to_owned()));
    }
    let rest = &head[magic.len()..];
    let header_len = rest
        .get(..4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
        .ok_or_else(|| bad("truncated in the bag header record".to_owned()))?;
    let header = rest
        .get(4..4 + header_len)
        .ok_or_else(|| bad("truncated in the bag header record".to_owned()))?;
    let mut index_pos = None;
    let mut i = 0;
    while let Some(len_bytes) = header.get(i..i + 4) {
        let len =
            u32::from_le_bytes([len_bytes[0], len_bytes[1], len_bytes[2], len_bytes[3]]) as usize;
        let field = header
            .get(i + 4..i + 4 + len)
            .ok_or_else(|| bad("bag header field runs past the header".to_owned()))?;
        if let Some(v) = field.strip_prefix(b"index_pos=")
            && let Ok(b) = <[u8; 8]>::try_from(v)
        {
            index_pos = Some(u64::from_le_bytes(b));
        }
        i += 4 + len;
    }
    let index_pos = index_pos.ok_or_else(|| bad("bag header has no index_pos".to_owned()))?;
    if index_pos == 0 || index_pos > file_len {
        return Err(bad(format!(
            "truncated or unindexed bag: index section at byte {index_pos}, file has {file_len} bytes (re-index it with `rosbag reindex`)"
        )));
    }
    Ok(())
}

fn decode_into(raw: &mut Raw, conn: &Conn, data: &[u8]) -> Result<(), ros1::DecodeError> {
    match conn.tp.as_str() {
        LASER_SCAN => {
            let s = ros1::decode_laser_scan(data)?;
            raw.scans.push((s.header.seq, s));
        }
        ODOMETRY => {
            let o = ros1::decode_odometry(data)?;
            if !raw.odom_child_frames.contains(&o.child_frame_id) {
                raw.odom_child_frames.push(o.child_frame_id.clone());
            }
            raw.odoms.push((o.header.seq, o));
        }
        TF_MESSAGE if conn.topic == "/tf_static" => {
            raw.static_tfs.extend(ros1::decode_tf_message(data)?);
        }
        _ => {}
    }
    Ok(())
}

/// `parent_from_child` for `child`, following `/tf_static` up to `root` (or as far as the
/// static tree goes when `root` is `None`). Returns the pose and the frames crossed.
fn static_chain(
    tfs: &[Transform],
    child: &str,
    root: Option<&str>,
) -> Option<(Pose2, Vec<String>)> {
    let mut pose = Pose2::IDENTITY;
    let mut frame = child.to_owned();
    let mut crossed = vec![frame.clone()];
    // At most as many hops as transforms: guards against cycles.
    for _ in 0..=tfs.len() {
        if Some(frame.as_str()) == root {
            return Some((pose, crossed));
        }
        let Some(t) = tfs
            .iter()
            .find(|t| t.child_frame_id.trim_start_matches('/') == frame.trim_start_matches('/'))
        else {
            return (root.is_none() && crossed.len() > 1).then_some((pose, crossed));
        };
        pose = Pose2::new(t.x_m, t.y_m, t.yaw_rad).compose(&pose);
        frame = t.header.frame_id.clone();
        crossed.push(frame.clone());
    }
    None
}

fn assemble(
    mut raw: Raw,
    mut meta: LogMeta,
    path: &Path,
    order: super::EventOrder,
) -> Result<SensorLog, DatasetError> {
    raw.scans.sort_by_key(|(seq, _)| *seq);
    raw.odoms.sort_by_key(|(seq, _)| *seq);
    let robot_frame = raw.odom_child_frames.first().cloned();
    let mut mounts: HashMap<String, Pose2> = HashMap::new();
    let odometry: Vec<OdometryInput> = raw
        .odoms
        .into_iter()
        .map(|(_, o)| OdometryInput {
            stamp_ns: o.header.stamp_ns,
            odom_from_robot: Pose2::new(o.x_m, o.y_m, o.yaw_rad),
        })
        .collect();
    let mut scans = Vec::with_capacity(raw.scans.len());
    for (_, s) in raw.scans {
        let robot_from_laser = match mounts.get(&s.header.frame_id) {
            Some(m) => *m,
            None => {
                let found =
                    static_chain(&raw.static_tfs, &s.header.frame_id, robot_frame.as_deref())
                        .or_else(|| static_chain(&raw.static_tfs, &s.header.frame_id, None));
                let m = match found {
                    Some((m, frames)) => {
                        meta.laser_offset_source = format!("/tf_static {}", frames.join(" <- "));
                        m
                    }
                    None => {
                        meta.laser_offset_source = format!(
                            "no /tf_static transform for laser frame {:?}: identity",
                            s.header.frame_id
                        );
                        Pose2::IDENTITY
                    }
                };
                meta.robot_from_laser = m;
                mounts.insert(s.header.frame_id.clone(), m);
                m
            }
        };
        if !(s.angle_increment_rad.is_finite() && s.angle_increment_rad != 0.0) {
            return Err(DatasetError::File {
                path: path.to_owned(),
                what: format!(
                    "scan seq {} has angle_increment {}",
                    s.header.seq, s.angle_increment_rad
                ),
            });
        }
        scans.push(LaserScanInput {
            stamp_ns: s.header.stamp_ns,
            angle_min_rad: f64::from(s.angle_min_rad),
            angle_increment_rad: f64::from(s.angle_increment_rad),
            range_max_m: f64::from(s.range_max_m),
            ranges_m: s.ranges_m,
            robot_from_laser,
        });
    }
    Ok(log::assemble(odometry, scans, meta, order))
}
