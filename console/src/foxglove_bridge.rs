//! The Foxglove bridge: a Foxglove WebSocket server (the official Foxglove SDK, the
//! `foxglove` crate) publishing what the console receives, so operators who already use
//! Foxglove can connect to `ws://<foxglove.listen>`.
//!
//! Channels (protobuf encoding, Foxglove's own schemas):
//! - `/robotN/scan` (`foxglove.LaserScan`) in frame `robotN/base_link`;
//! - `/robotN/pose` (`foxglove.PoseInFrame`) in the robot's pose frame: `map` once the
//!   robot reports global poses, `robotN/local` (its own local SLAM frame) before;
//! - `/tf` (`foxglove.FrameTransforms`): `map` or `robotN/local` → `robotN/base_link` for
//!   every pose;
//! - `/map` (`foxglove.Grid`, frame `map`, one UINT8 field `occupancy` holding the
//!   map_server pixel: 0 occupied, 254 free, 205 unknown) when a global map summary or
//!   tile arrives, at most every [`MAP_PERIOD_NS`] (the master's periodic summary brings
//!   late changes).
//!
//! The SDK (0.30) negotiates the `foxglove.sdk.v1` WebSocket subprotocol (the renamed
//! `foxglove.websocket.v1`; same JSON control messages and binary message frames) and keeps
//! a bounded per-client queue that drops the oldest messages for a slow client.
//! The server has no authentication: it is off by default and, when enabled, should listen
//! on 127.0.0.1 or a trusted network only.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use foxglove::schemas::packed_element_field::NumericType;
use foxglove::schemas::{
    FrameTransform, FrameTransforms, Grid, LaserScan, PackedElementField, Pose, PoseInFrame,
    Quaternion, Timestamp, Vector2, Vector3,
};
use foxglove::{Channel, Context, WebSocketServer, WebSocketServerHandle};
use meshslam_wire::{Frame, PoseEstimate};
use tracing::{info, warn};

use crate::error::ConsoleError;
use crate::mesh::Decoded;

/// Robots given channels (bounded like the state's robot table).
const MAX_ROBOTS: usize = 256;
/// Messages queued per Foxglove client before the oldest are dropped.
const CLIENT_BACKLOG: usize = 1024;
/// The `/map` grid is re-rendered at most this often.
pub const MAP_PERIOD_NS: u64 = 2_000_000_000;

struct RobotChannels {
    scan: Channel<LaserScan>,
    pose: Channel<PoseInFrame>,
}

/// A running Foxglove WebSocket server and its channels.
pub struct Bridge {
    context: Arc<Context>,
    handle: Mutex<Option<WebSocketServerHandle>>,
    /// Where the server listens (the bound port when the config said 0).
    pub addr: SocketAddr,
    robots: Mutex<BTreeMap<u16, RobotChannels>>,
    tf: Channel<FrameTransforms>,
    map: Channel<Grid>,
    map_sent_ns: Mutex<Option<u64>>,
}

impl std::fmt::Debug for Bridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bridge")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

fn timestamp(stamp_ns: u64) -> Timestamp {
    let sec = u32::try_from(stamp_ns / 1_000_000_000).unwrap_or(u32::MAX);
    // Always < 1e9, so it fits.
    let nsec = (stamp_ns % 1_000_000_000) as u32;
    Timestamp::new(sec, nsec)
}

/// A rotation of `theta_rad` about z.
fn yaw(theta_rad: f64) -> Quaternion {
    let half = theta_rad * 0.5;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: half.sin(),
        w: half.cos(),
    }
}

/// The frame a robot's pose is expressed in.
pub fn pose_frame(robot: u16, frame: Frame) -> String {
    match frame {
        Frame::Global => "map".to_owned(),
        Frame::Local => format!("robot{robot}/local"),
    }
}

pub fn base_frame(robot: u16) -> String {
    format!("robot{robot}/base_link")
}

fn pose_of(p: &PoseEstimate) -> Pose {
    Pose {
        position: Some(Vector3 {
            x: f64::from(p.x_m),
            y: f64::from(p.y_m),
            z: 0.0,
        }),
        orientation: Some(yaw(f64::from(p.theta_rad))),
    }
}

impl Bridge {
    /// Starts the server on `addr` (port 0: any free port).
    pub async fn start(addr: SocketAddr) -> Result<Arc<Self>, ConsoleError> {
        let context = Context::new();
        let handle = WebSocketServer::new()
            .name("meshslam-console")
            .bind(addr.ip().to_string(), addr.port())
            .context(&context)
            .message_backlog_size(CLIENT_BACKLOG)
            .start()
            .await
            .map_err(|e| ConsoleError::Foxglove {
                addr: addr.to_string(),
                reason: e.to_string(),
            })?;
        let bound = SocketAddr::new(addr.ip(), handle.port());
        let tf = context.channel_builder("/tf").build::<FrameTransforms>();
        let map = context.channel_builder("/map").build::<Grid>();
        info!(addr = %bound, "Foxglove WebSocket server up: connect Foxglove to ws://{bound}");
        Ok(Arc::new(Self {
            context,
            handle: Mutex::new(Some(handle)),
            addr: bound,
            robots: Mutex::new(BTreeMap::new()),
            tf,
            map,
            map_sent_ns: Mutex::new(None),
        }))
    }

    fn with_robot(&self, robot: u16, f: impl FnOnce(&RobotChannels)) {
        let Ok(mut robots) = self.robots.lock() else {
            return;
        };
        if !robots.contains_key(&robot) {
            if robots.len() >= MAX_ROBOTS {
                return;
            }
            let channels = RobotChannels {
                scan: self
                    .context
                    .channel_builder(format!("/robot{robot}/scan"))
                    .build::<LaserScan>(),
                pose: self
                    .context
                    .channel_builder(format!("/robot{robot}/pose"))
                    .build::<PoseInFrame>(),
            };
            robots.insert(robot, channels);
        }
        if let Some(channels) = robots.get(&robot) {
            f(channels);
        }
    }

    /// Publishes one decoded sample received at `now_ns` (the messages' log time; their
    /// header stamps are the sender's `stamp_ns`).
    pub(crate) fn publish(&self, decoded: &Decoded, now_ns: u64) {
        match decoded {
            Decoded::Scan {
                robot,
                stamp_ns,
                scan,
            } => {
                let ranges: Vec<f64> = scan
                    .beams()
                    // Foxglove draws no point for an infinite range.
                    .map(|(_, r)| r.map_or(f64::INFINITY, f64::from))
                    .collect();
                let start = f64::from(scan.angle_min_rad);
                let end =
                    start + f64::from(scan.angle_increment_rad) * (ranges.len().max(1) - 1) as f64;
                let msg = LaserScan {
                    timestamp: Some(timestamp(*stamp_ns)),
                    frame_id: base_frame(*robot),
                    pose: Some(Pose {
                        position: Some(Vector3::default()),
                        orientation: Some(yaw(0.0)),
                    }),
                    start_angle: start,
                    end_angle: end,
                    ranges,
                    intensities: Vec::new(),
                };
                self.with_robot(*robot, |c| c.scan.log_with_time(&msg, now_ns));
            }
            Decoded::Pose {
                robot,
                stamp_ns,
                pose,
            } => {
                let parent = pose_frame(*robot, pose.frame);
                let msg = PoseInFrame {
                    timestamp: Some(timestamp(*stamp_ns)),
                    frame_id: parent.clone(),
                    pose: Some(pose_of(pose)),
                };
                self.with_robot(*robot, |c| c.pose.log_with_time(&msg, now_ns));
                let tf = FrameTransforms {
                    transforms: vec![FrameTransform {
                        timestamp: Some(timestamp(*stamp_ns)),
                        parent_frame_id: parent,
                        child_frame_id: base_frame(*robot),
                        translation: pose_of(pose).position,
                        rotation: Some(yaw(f64::from(pose.theta_rad))),
                    }],
                };
                self.tf.log_with_time(&tf, now_ns);
            }
            _ => {}
        }
    }

    /// Publishes the global map as a `foxglove.Grid` unless one went out within
    /// [`MAP_PERIOD_NS`] of `now_ns`.
    pub(crate) fn publish_map(&self, map: &crate::map::GlobalMap, now_ns: u64) {
        let Ok(mut sent) = self.map_sent_ns.lock() else {
            return;
        };
        if sent.is_some_and(|t| now_ns.saturating_sub(t) < MAP_PERIOD_NS) {
            return;
        }
        let raster = match map.raster() {
            Ok(Some(r)) => r,
            Ok(None) => return,
            Err(why) => {
                warn!(%why, "the global map is not sent to Foxglove");
                return;
            }
        };
        *sent = Some(now_ns);
        // Grid rows start at the origin and go along +y: the raster's rows reversed.
        let mut data = Vec::with_capacity(raster.pixels.len());
        for row in raster.pixels.chunks(raster.width.max(1)).rev() {
            data.extend_from_slice(row);
        }
        let (Ok(columns), Ok(stride)) = (u32::try_from(raster.width), u32::try_from(raster.width))
        else {
            return;
        };
        let grid = Grid {
            timestamp: Some(timestamp(now_ns)),
            frame_id: "map".to_owned(),
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: raster.origin_x_m,
                    y: raster.origin_y_m,
                    z: 0.0,
                }),
                orientation: Some(yaw(0.0)),
            }),
            column_count: columns,
            cell_size: Some(Vector2 {
                x: raster.resolution_m,
                y: raster.resolution_m,
            }),
            row_stride: stride,
            cell_stride: 1,
            fields: vec![PackedElementField {
                name: "occupancy".to_owned(),
                offset: 0,
                r#type: NumericType::Uint8 as i32,
            }],
            data: data.into(),
        };
        self.map.log_with_time(&grid, now_ns);
    }

    /// Stops the server (clients are disconnected).
    pub async fn stop(&self) {
        let handle = match self.handle.lock() {
            Ok(mut h) => h.take(),
            Err(_) => None,
        };
        if let Some(handle) = handle {
            handle.stop().wait().await;
        } else {
            warn!("the Foxglove server was already stopped");
        }
    }
}
