//! The console's live picture of the mission, fed by decoded mesh messages, and the
//! incremental views sent to browsers.
//!
//! Every change bumps a revision counter; each robot, link and relay remembers the revision
//! of its last change, and trajectories only grow at the end, so a browser that has seen
//! revision `r` is sent only what changed after `r` plus the new trajectory points
//! ([`MissionState::delta_since`]). That keeps the console usable over a thin link.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use meshslam_wire::msg::map::TILE_CELLS;
use meshslam_wire::{
    ConstraintList, ConstraintStatus, Frame, FrontierAssignment, GlobalMapSummary, GlobalMapTile,
    LaserScan, LinkQuality, LinkSummary, MapMark, MapVersion, MarkKind, Mode, NodeId,
    ObjectOfInterest, OoiStatus, PoseEstimate, RelayTelemetry, RobotId, RobotRole, Status,
    SubmapId,
};
use serde::Serialize;

use crate::config::UiConfig;
use crate::coverage::{self, CoverageView};
use crate::map::{GlobalMap, MapHeader, TileView};
use crate::takers::Takers;

/// Alerts kept for the UI.
const MAX_ALERTS: usize = 200;
/// Links and relays tracked (bounded against a flood of forged keys).
const MAX_LINKS: usize = 4096;
const MAX_RELAYS: usize = 256;
const MAX_ROBOTS: usize = 256;
const MAX_OOIS: usize = 10_000;
const MAX_MARKS: usize = 10_000;

/// A robot as the UI shows it.
#[derive(Debug, Clone, Serialize)]
pub struct RobotView {
    pub id: u16,
    /// `map_from_robot`: x, y, θ, in `frame` (sent to browsers to 1 cm and 1 mrad).
    #[serde(serialize_with = "ser_pose")]
    pub pose: Option<[f32; 3]>,
    pub frame: Option<&'static str>,
    pub battery_pct: Option<f32>,
    pub mode: Option<&'static str>,
    /// The goal mark the robot reports going to or holding (status `goal_mark`).
    pub goal_mark: Option<u32>,
    pub role: Option<&'static str>,
    pub carries_relay: bool,
    pub map_version: Option<u64>,
    /// Worst link the robot reported (dBm), for colouring.
    pub min_rssi_dbm: Option<f32>,
    pub last_seen_ns: u64,
    /// Liveliness token present.
    pub alive: bool,
    pub lost: bool,
    /// Distance driven, metres (sum of pose-to-pose steps in one frame; see
    /// [`MAX_POSE_STEP_M`]). Sent to browsers to 1 cm.
    #[serde(serialize_with = "ser_cm")]
    pub driven_m: f64,
    /// The latest scan's hit points in the robot frame (downsampled), metres. Sent to
    /// browsers in [`Delta::scans`] only when a new scan arrived.
    #[serde(skip)]
    pub scan_robot_m: Vec<[f32; 2]>,
    #[serde(skip)]
    pub trajectory_map_m: Vec<[f32; 2]>,
    /// Revision of the last change other than pose or scan (status, liveliness, lost).
    #[serde(skip)]
    changed_rev: u64,
    /// Revision of the last pose (sent alone, compactly, in [`Delta::poses`]).
    #[serde(skip)]
    pose_rev: u64,
    #[serde(skip)]
    scan_rev: u64,
    /// The previous pose (x, y, frame) the driven distance is counted from.
    #[serde(skip)]
    last_pose: Option<(f32, f32, Frame)>,
}

/// What of a robot a message changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    /// Status, liveliness: the whole view goes to browsers again.
    View,
    Pose,
    Scan,
}

/// A pose step longer than this is a jump (a frame correction, a restart), not driving.
pub const MAX_POSE_STEP_M: f32 = 2.0;

impl RobotView {
    fn new(id: u16) -> Self {
        Self {
            id,
            pose: None,
            frame: None,
            battery_pct: None,
            mode: None,
            goal_mark: None,
            role: None,
            carries_relay: false,
            map_version: None,
            min_rssi_dbm: None,
            last_seen_ns: 0,
            alive: false,
            lost: false,
            driven_m: 0.0,
            scan_robot_m: Vec::new(),
            trajectory_map_m: Vec::new(),
            changed_rev: 0,
            pose_rev: 0,
            scan_rev: 0,
            last_pose: None,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct LinkView {
    pub a: String,
    pub b: String,
    pub rssi_dbm: f32,
    pub loss: f32,
    pub latency_ms: f32,
    pub rate_kbps: f32,
    pub up: bool,
    pub last_seen_ns: u64,
    #[serde(skip)]
    changed_rev: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct RelayView {
    pub id: u16,
    pub neighbours: usize,
    pub uptime_s: f64,
    pub alive: bool,
    pub last_seen_ns: u64,
    #[serde(skip)]
    changed_rev: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct OoiView {
    pub robot: u16,
    pub id: u32,
    pub kind: String,
    pub status: &'static str,
    pub x_m: f32,
    pub y_m: f32,
    /// Position covariance `[xx, xy, yy]` (m²), for the uncertainty ellipse.
    pub covariance: [f32; 3],
    pub confidence: f32,
    /// `map` (the global map frame) or `robotN/local` (the finder's local SLAM frame).
    pub frame: String,
    /// When it was first seen (the finder's clock), ns.
    pub first_seen_ns: u64,
    /// The operator's note.
    pub note: String,
    #[serde(skip)]
    changed_rev: u64,
}

/// A map mark (goal, dock, home, danger zone).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkView {
    pub id: u32,
    /// `goal`, `dock`, `home`, `danger_zone`.
    pub kind: &'static str,
    pub x_m: f32,
    pub y_m: f32,
    pub radius_m: f32,
    /// `map` or `local`.
    pub frame: &'static str,
    pub for_robot: Option<u16>,
    /// For a goal for any robot: the robots a master's task split handed it to (one;
    /// two only in a split mesh, one per part), empty while nobody has it.
    pub taken_by: Vec<u16>,
    pub label: String,
    /// Taken off the map (kept so browsers learn of the removal).
    pub removed: bool,
    /// The console that placed it.
    pub by: String,
    #[serde(skip)]
    changed_rev: u64,
}

impl MarkView {
    /// The wire message for this mark (`None` for a kind this build does not know).
    pub fn to_wire(&self) -> Option<MapMark> {
        let kind = match self.kind {
            "goal" => MarkKind::Goal,
            "dock" => MarkKind::Dock,
            "home" => MarkKind::Home,
            "danger_zone" => MarkKind::DangerZone,
            _ => return None,
        };
        Some(MapMark {
            id: self.id,
            kind,
            x_m: self.x_m,
            y_m: self.y_m,
            radius_m: self.radius_m,
            frame: if self.frame == "map" {
                Frame::Global
            } else {
                Frame::Local
            },
            for_robot: self.for_robot.map(meshslam_wire::RobotId),
            label: self.label.clone(),
            removed: self.removed,
        })
    }
}

pub fn mark_kind_name(kind: MarkKind) -> &'static str {
    match kind {
        MarkKind::Goal => "goal",
        MarkKind::Dock => "dock",
        MarkKind::Home => "home",
        MarkKind::DangerZone => "danger_zone",
    }
}

/// One inter-robot constraint as the merge review lists it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConstraintView {
    /// Stable id, the same on every node: `<robot>.<seq>-<robot>.<seq>` of sub-maps `a`
    /// and `b` (see [`constraint_id`]).
    pub id: String,
    /// Sub-map `a`: robot, seq.
    pub a: [u32; 2],
    pub b: [u32; 2],
    /// Pose of `b` in `a`'s frame: x, y (m), θ (rad).
    pub a_from_b: [f32; 3],
    pub score: f32,
    /// `accepted`, `rejected_by_operator`, `outlier_consistency`, `outlier_graph`.
    pub status: &'static str,
}

/// The master's latest constraint list.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConstraintsView {
    /// The map version the list belongs to.
    pub version: u64,
    pub digest_hex: String,
    pub master: u16,
    /// How many the master has (the list may be cut to the accepted and rejected ones).
    pub total: u32,
    pub constraints: Vec<ConstraintView>,
}

/// The id of the constraint between sub-maps `a` and `b`.
pub fn constraint_id(a: SubmapId, b: SubmapId) -> String {
    format!("{}.{}-{}.{}", a.robot.0, a.seq, b.robot.0, b.seq)
}

/// Parses [`constraint_id`]'s form back; `None` unless it names two sub-maps of different
/// robots, `a < b`.
pub fn parse_constraint_id(id: &str) -> Option<(SubmapId, SubmapId)> {
    let one = |s: &str| -> Option<SubmapId> {
        let (robot, seq) = s.split_once('.')?;
        Some(SubmapId {
            robot: RobotId(robot.parse().ok()?),
            seq: seq.parse().ok()?,
        })
    };
    let (a, b) = id.split_once('-')?;
    let (a, b) = (one(a)?, one(b)?);
    (a < b && a.robot != b.robot).then_some((a, b))
}

fn status_name(s: ConstraintStatus) -> &'static str {
    match s {
        ConstraintStatus::Accepted => "accepted",
        ConstraintStatus::RejectedByOperator => "rejected_by_operator",
        ConstraintStatus::RejectedByConsistency => "outlier_consistency",
        ConstraintStatus::RejectedByGraph => "outlier_graph",
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Alert {
    pub rev: u64,
    pub stamp_ns: u64,
    pub kind: &'static str,
    pub text: String,
}

/// What one browser update carries.
#[derive(Debug, Clone, Serialize)]
pub struct Delta {
    pub rev: u64,
    pub now_ns: u64,
    /// True when this is a full snapshot (the browser drops what it had).
    pub full: bool,
    pub master: Option<u16>,
    pub map: Option<MapView>,
    /// Robots whose view changed (status, liveliness, lost, first sight), in full.
    pub robots: Vec<RobotView>,
    /// Robots of which only the pose changed: `map_from_robot` x, y (1 cm), θ (1 mrad),
    /// in the frame their view names. The browser takes the event's `now_ns` as their
    /// last-seen time.
    pub poses: BTreeMap<u16, [f32; 3]>,
    /// The latest scan points (robot frame, m) of robots that sent a new scan, as many as
    /// the stream's budget allows (the rest follow in later events, oldest first; a newer
    /// scan replaces one not sent yet).
    pub scans: BTreeMap<u16, Vec<[f32; 2]>>,
    /// New trajectory points per robot id: (index of the first point, points).
    pub trajectories: BTreeMap<u16, (usize, Vec<[f32; 2]>)>,
    pub links: Vec<LinkView>,
    pub relays: Vec<RelayView>,
    pub oois: Vec<OoiView>,
    pub alerts: Vec<Alert>,
    /// The global map's geometry and identity, when it changed (or in a snapshot).
    pub map_image: Option<MapHeader>,
    /// Global map tiles that changed.
    pub tiles: Vec<TileView>,
    /// Map marks that changed (removed ones with `removed: true`).
    pub marks: Vec<MarkView>,
    /// The master's inter-robot constraints, when the list changed (or in a snapshot).
    pub constraints: Option<ConstraintsView>,
    /// Coverage and KQ, when they changed (or in a snapshot).
    pub coverage: Option<CoverageView>,
    /// The mesh's connected parts, when they changed (or in a snapshot).
    pub partitions: Option<Vec<Vec<String>>>,
    /// Each merged robot's `global_from_local` (x, y, θ), when they changed (or in a
    /// snapshot).
    pub placements: Option<BTreeMap<u16, [f32; 3]>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct MapView {
    pub version: u64,
    /// The version's SHA-256 digest, lowercase hex.
    pub digest_hex: String,
}

fn digest_hex(v: &MapVersion) -> MapView {
    MapView {
        version: v.version,
        digest_hex: v.digest.iter().map(|b| format!("{b:02x}")).collect(),
    }
}

/// How far along one browser is (kept by its update stream).
#[derive(Debug, Clone, Default)]
pub struct Cursor {
    pub rev: u64,
    pub trajectory_len: BTreeMap<u16, usize>,
    /// Per robot, the scan revision last sent.
    pub scan_sent: BTreeMap<u16, u64>,
}

/// About how many JSON bytes a scan of `points` points takes (`[-12.34,5.67],`).
fn scan_json_bytes(points: usize) -> usize {
    16 + points * 14
}

/// The live mission picture.
#[derive(Debug)]
pub struct MissionState {
    ui: UiConfig,
    rev: u64,
    robots: BTreeMap<u16, RobotView>,
    links: BTreeMap<(NodeId, NodeId), LinkView>,
    relays: BTreeMap<u16, RelayView>,
    oois: BTreeMap<(u16, u32), OoiView>,
    alerts: VecDeque<Alert>,
    master: Option<u16>,
    map: Option<MapVersion>,
    map_rev: u64,
    master_rev: u64,
    global: GlobalMap,
    marks: BTreeMap<u32, MarkView>,
    /// Who took each goal mark for any robot, from the masters' task splits.
    takers: Takers,
    constraints: Option<ConstraintsView>,
    constraints_rev: u64,
    coverage: Option<CoverageView>,
    coverage_rev: u64,
    /// Connected parts of the mesh, from the links the robots' radios report.
    partitions: Vec<Vec<String>>,
    partitions_rev: u64,
    /// Where each merged robot's local frame sits in the global map (`global_from_local`
    /// x, y, θ), from the master's summary: the browser draws local poses, trajectories
    /// and scans through it on the global map.
    placements: BTreeMap<u16, [f32; 3]>,
    placements_rev: u64,
    /// Messages rejected at decode (shown in the UI's footer).
    pub malformed: u64,
}

/// Rounded to the centimetre.
fn cm(v: f32) -> f32 {
    (v * 100.0).round() / 100.0
}

// Browsers get positions to the centimetre and angles to the milliradian: the display
// needs no more, and a full-precision f32 is twice the JSON (the stream's bytes are what a
// thin link to the operator pays for).
fn display_pose([x, y, theta]: [f32; 3]) -> [f32; 3] {
    [cm(x), cm(y), (theta * 1000.0).round() / 1000.0]
}

fn ser_pose<S: serde::Serializer>(pose: &Option<[f32; 3]>, s: S) -> Result<S::Ok, S::Error> {
    pose.map(display_pose).serialize(s)
}

fn ser_cm<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    ((v * 100.0).round() / 100.0).serialize(s)
}

/// An `f32` as the `f64` of its shortest decimal form (0.1f32 is 0.1, not
/// 0.10000000149011612), so exported YAML reads as the sender meant it.
fn decimal(v: f32) -> f64 {
    v.to_string().parse().unwrap_or(f64::from(v))
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Idle => "idle",
        Mode::Exploring => "exploring",
        Mode::Paused => "paused",
        Mode::ReturningHome => "returning home",
        Mode::GoingTo => "going to point",
        Mode::Teleop => "teleop",
        Mode::EStopped => "E-STOPPED",
        Mode::Fault => "fault",
    }
}

impl MissionState {
    pub fn new(ui: UiConfig) -> Self {
        Self {
            ui,
            rev: 0,
            robots: BTreeMap::new(),
            placements: BTreeMap::new(),
            placements_rev: 0,
            partitions: Vec::new(),
            partitions_rev: 0,
            links: BTreeMap::new(),
            relays: BTreeMap::new(),
            oois: BTreeMap::new(),
            alerts: VecDeque::new(),
            master: None,
            map: None,
            map_rev: 0,
            master_rev: 0,
            global: GlobalMap::new(usize::from(TILE_CELLS)),
            marks: BTreeMap::new(),
            takers: Takers::default(),
            constraints: None,
            constraints_rev: 0,
            coverage: None,
            coverage_rev: 0,
            malformed: 0,
        }
    }

    /// The master's latest inter-robot constraint list.
    pub fn constraints(&self) -> Option<&ConstraintsView> {
        self.constraints.as_ref()
    }

    /// Coverage and KQ as of the last [`MissionState::tick`].
    pub fn coverage(&self) -> Option<&CoverageView> {
        self.coverage.as_ref()
    }

    pub fn revision(&self) -> u64 {
        self.rev
    }

    /// Ids of every robot seen so far (alive or not), ascending.
    pub fn robot_ids(&self) -> Vec<u16> {
        self.robots.keys().copied().collect()
    }

    pub fn robot(&self, id: u16) -> Option<&RobotView> {
        self.robots.get(&id)
    }

    pub fn master(&self) -> Option<u16> {
        self.master
    }

    /// Every robot, by id.
    pub fn robots(&self) -> impl Iterator<Item = &RobotView> {
        self.robots.values()
    }

    /// Every object of interest, by (finder, id).
    pub fn oois(&self) -> impl Iterator<Item = &OoiView> {
        self.oois.values()
    }

    /// Every link, by its ends.
    pub fn links(&self) -> impl Iterator<Item = &LinkView> {
        self.links.values()
    }

    /// The alerts kept (oldest first).
    pub fn alerts(&self) -> impl Iterator<Item = &Alert> {
        self.alerts.iter()
    }

    /// The global map (tiles) as received.
    pub fn global_map(&self) -> &GlobalMap {
        &self.global
    }

    /// Every map mark, removed ones included, by id.
    pub fn marks(&self) -> impl Iterator<Item = &MarkView> {
        self.marks.values()
    }

    pub fn mark(&self, id: u32) -> Option<&MarkView> {
        self.marks.get(&id)
    }

    /// The master's current map version, as last reported.
    pub fn map_version(&self) -> Option<MapView> {
        self.map.as_ref().map(digest_hex)
    }

    fn bump(&mut self) -> u64 {
        self.rev += 1;
        self.rev
    }

    fn alert(&mut self, now_ns: u64, kind: &'static str, text: String) {
        let rev = self.bump();
        if self.alerts.len() == MAX_ALERTS {
            self.alerts.pop_front();
        }
        self.alerts.push_back(Alert {
            rev,
            stamp_ns: now_ns,
            kind,
            text,
        });
    }

    /// The robot's entry, created on first sight (`None` when the table is full).
    /// Robot `id` (created on first sight), seen at `now_ns`; `part` says what changed. A
    /// pose or a scan alone does not resend the robot's whole view to browsers.
    fn robot_mut(&mut self, id: u16, now_ns: u64, part: Part) -> Option<&mut RobotView> {
        let joined = !self.robots.contains_key(&id);
        if joined {
            if self.robots.len() >= MAX_ROBOTS {
                return None;
            }
            self.robots.insert(id, RobotView::new(id));
            self.alert(now_ns, "robot-joined", format!("robot {id} joined"));
        }
        let rev = self.bump();
        let robot = self.robots.get_mut(&id)?;
        if joined || robot.lost || part == Part::View {
            robot.changed_rev = rev;
        }
        match part {
            Part::View => {}
            Part::Pose => robot.pose_rev = rev,
            Part::Scan => robot.scan_rev = rev,
        }
        robot.lost = false;
        robot.last_seen_ns = now_ns;
        Some(robot)
    }

    pub fn on_status(&mut self, id: u16, status: &Status, now_ns: u64) {
        let was_lost = self.robots.get(&id).is_some_and(|r| r.lost);
        let Some(r) = self.robot_mut(id, now_ns, Part::View) else {
            return;
        };
        r.battery_pct = Some(status.battery_pct);
        r.mode = Some(mode_name(status.mode));
        r.goal_mark = status.goal_mark;
        r.role = Some(match status.role {
            RobotRole::Master => "master",
            RobotRole::Follower => "follower",
        });
        r.carries_relay = status.carries_relay;
        r.map_version = status.map.map(|m| m.version);
        r.min_rssi_dbm = status
            .link_summary
            .iter()
            .filter(|l| l.up)
            .map(|l| l.rssi_dbm)
            .reduce(f32::min);
        if was_lost {
            self.alert(now_ns, "robot-back", format!("robot {id} is back"));
        }
        self.on_link_summary(NodeId::Robot(RobotId(id)), &status.link_summary, now_ns);
        if status.role == RobotRole::Master && self.master != Some(id) {
            let before = self.master.replace(id);
            self.master_rev = self.bump();
            let why = match before {
                Some(old) => format!("robot {id} is master (was robot {old})"),
                None => format!("robot {id} is master"),
            };
            self.alert(now_ns, "master-change", why);
        } else if status.role == RobotRole::Follower && self.master == Some(id) {
            self.master = None;
            self.master_rev = self.bump();
            self.alert(
                now_ns,
                "master-change",
                format!("robot {id} is no longer master"),
            );
        }
        if let Some(map) = status.map
            && self
                .map
                .is_none_or(|m| m.version < map.version || m.digest != map.digest)
            && status.role == RobotRole::Master
        {
            self.map = Some(map);
            self.map_rev = self.bump();
        }
    }

    pub fn on_pose(&mut self, id: u16, pose: &PoseEstimate, now_ns: u64) {
        let spacing = self.ui.trajectory_spacing_m as f32;
        let max_points = self.ui.max_trajectory_points;
        let Some(r) = self.robot_mut(id, now_ns, Part::Pose) else {
            return;
        };
        r.pose = Some([pose.x_m, pose.y_m, pose.theta_rad]);
        if let Some((x, y, frame)) = r.last_pose
            && frame == pose.frame
        {
            let step = (pose.x_m - x).hypot(pose.y_m - y);
            if step.is_finite() && step <= MAX_POSE_STEP_M {
                r.driven_m += f64::from(step);
            }
        }
        r.last_pose = Some((pose.x_m, pose.y_m, pose.frame));
        let frame = Some(match pose.frame {
            Frame::Local => "local",
            Frame::Global => "global",
        });
        if r.frame != frame {
            // The whole view goes again when the frame changes (its name is in it).
            r.frame = frame;
            r.changed_rev = r.pose_rev;
        }
        let far_enough = r.trajectory_map_m.last().is_none_or(|p| {
            let (dx, dy) = (p[0] - pose.x_m, p[1] - pose.y_m);
            dx * dx + dy * dy >= spacing * spacing
        });
        if far_enough {
            if r.trajectory_map_m.len() >= max_points {
                // Keep every other point: the whole path stays visible at half the density.
                // Browsers see this as a rewrite (the trajectory got shorter).
                let halved: Vec<[f32; 2]> = r.trajectory_map_m.iter().step_by(2).copied().collect();
                r.trajectory_map_m = halved;
            }
            r.trajectory_map_m.push([pose.x_m, pose.y_m]);
        }
    }

    pub fn on_scan(&mut self, id: u16, scan: &LaserScan, now_ns: u64) {
        let beams = self.ui.scan_display_beams;
        let Some(r) = self.robot_mut(id, now_ns, Part::Scan) else {
            return;
        };
        let step = scan.len().div_ceil(beams.max(1)).max(1);
        r.scan_robot_m = scan
            .beams()
            .step_by(step)
            .filter_map(|(angle, range)| {
                // Centimetres are plenty for display and halve the JSON.
                range.map(|range_m| [cm(range_m * angle.cos()), cm(range_m * angle.sin())])
            })
            .collect();
    }

    pub fn on_link(&mut self, link: &LinkQuality, now_ns: u64) {
        let key = (link.a.min(link.b), link.a.max(link.b));
        if !self.links.contains_key(&key) && self.links.len() >= MAX_LINKS {
            return;
        }
        let was_up = self.links.get(&key).map(|l| l.up);
        let rev = self.bump();
        self.links.insert(
            key,
            LinkView {
                a: key.0.to_string(),
                b: key.1.to_string(),
                rssi_dbm: link.rssi_dbm,
                loss: link.loss,
                latency_ms: link.latency_ms,
                rate_kbps: link.rate_kbps,
                up: link.up,
                last_seen_ns: now_ns,
                changed_rev: rev,
            },
        );
        match (was_up, link.up) {
            (Some(true), false) => {
                self.alert(
                    now_ns,
                    "link-down",
                    format!("link {} - {} is down", key.0, key.1),
                );
            }
            (Some(false), true) => {
                self.alert(
                    now_ns,
                    "link-up",
                    format!("link {} - {} is up again", key.0, key.1),
                );
            }
            _ => {}
        }
    }

    /// The links robot `me`'s radio reports (its status): each becomes or refreshes a link
    /// view (latency and rate unknown), a link of `me` it no longer reports is down, and
    /// the mesh's connected parts are recomputed. No alert per link (radio links at the
    /// edge of range flap); a change in the number of parts raises one.
    fn on_link_summary(&mut self, me: NodeId, links: &[LinkSummary], now_ns: u64) {
        let reported: BTreeSet<NodeId> = links.iter().map(|l| l.peer).collect();
        for l in links.iter().filter(|l| l.peer != me) {
            let key = (me.min(l.peer), me.max(l.peer));
            if !self.links.contains_key(&key) && self.links.len() >= MAX_LINKS {
                continue;
            }
            // A repeat of what the view holds only refreshes it (browsers are not sent it
            // again).
            if let Some(v) = self.links.get_mut(&key)
                && (v.rssi_dbm, v.loss, v.up) == (l.rssi_dbm, l.loss, l.up)
            {
                v.last_seen_ns = now_ns;
                continue;
            }
            let rev = self.bump();
            let view = self.links.entry(key).or_insert_with(|| LinkView {
                a: key.0.to_string(),
                b: key.1.to_string(),
                rssi_dbm: l.rssi_dbm,
                loss: l.loss,
                latency_ms: f32::NAN,
                rate_kbps: f32::NAN,
                up: l.up,
                last_seen_ns: now_ns,
                changed_rev: rev,
            });
            view.rssi_dbm = l.rssi_dbm;
            view.loss = l.loss;
            view.up = l.up;
            view.last_seen_ns = now_ns;
            view.changed_rev = rev;
        }
        let gone: Vec<(NodeId, NodeId)> = self
            .links
            .iter()
            .filter(|(k, v)| {
                v.up && (k.0 == me || k.1 == me) && {
                    let other = if k.0 == me { k.1 } else { k.0 };
                    !reported.contains(&other)
                }
            })
            .map(|(k, _)| *k)
            .collect();
        for key in gone {
            let rev = self.bump();
            if let Some(v) = self.links.get_mut(&key) {
                v.up = false;
                v.changed_rev = rev;
            }
        }
        self.update_partitions(now_ns);
    }

    /// The connected parts of the mesh over the up links heard from within
    /// `ui.robot_lost_after_ms` (robots, and the relays and consoles some robot hears); a
    /// change in their number raises a "partition" alert.
    fn update_partitions(&mut self, now_ns: u64) {
        let fresh_ns = self.ui.robot_lost_after_ms.saturating_mul(1_000_000);
        let mut parent: BTreeMap<NodeId, NodeId> = BTreeMap::new();
        fn root(parent: &mut BTreeMap<NodeId, NodeId>, n: NodeId) -> NodeId {
            let mut r = n;
            while let Some(&p) = parent.get(&r) {
                if p == r {
                    break;
                }
                r = p;
            }
            parent.insert(n, r);
            r
        }
        for ((a, b), v) in &self.links {
            if now_ns.saturating_sub(v.last_seen_ns) > fresh_ns {
                continue;
            }
            // A robot is in the picture with its reports (alone when all its links are
            // down); a relay or the console only through an up link, since they report
            // nothing themselves (a relay no robot hears is not a split).
            for n in [*a, *b] {
                if v.up || matches!(n, NodeId::Robot(_)) {
                    parent.entry(n).or_insert(n);
                }
            }
            if v.up {
                let (ra, rb) = (root(&mut parent, *a), root(&mut parent, *b));
                if ra != rb {
                    parent.insert(ra.max(rb), ra.min(rb));
                }
            }
        }
        let nodes: Vec<NodeId> = parent.keys().copied().collect();
        let mut parts: BTreeMap<NodeId, Vec<String>> = BTreeMap::new();
        for n in nodes {
            let r = root(&mut parent, n);
            parts.entry(r).or_default().push(n.to_string());
        }
        let parts: Vec<Vec<String>> = parts.into_values().collect();
        if parts == self.partitions {
            return;
        }
        let (before, after) = (self.partitions.len(), parts.len());
        self.partitions = parts;
        self.partitions_rev = self.bump();
        // No alert when link reports start or all go stale (no picture is not a change).
        if before > 0 && after > 0 && after != before {
            let text = self
                .partitions
                .iter()
                .map(|p| p.join(", "))
                .collect::<Vec<_>>()
                .join(" | ");
            if after > before {
                self.alert(
                    now_ns,
                    "partition",
                    format!("mesh split into {after} parts: {text}"),
                );
            } else {
                self.alert(
                    now_ns,
                    "partition",
                    format!("mesh parts joined ({after} now): {text}"),
                );
            }
        }
    }

    /// The mesh's connected parts (node names), from the robots' reported links.
    pub fn partitions(&self) -> &[Vec<String>] {
        &self.partitions
    }

    pub fn on_relay(&mut self, id: u16, telemetry: &RelayTelemetry, now_ns: u64) {
        if !self.relays.contains_key(&id) && self.relays.len() >= MAX_RELAYS {
            return;
        }
        let rev = self.bump();
        let alive = self.relays.get(&id).is_some_and(|r| r.alive);
        self.relays.insert(
            id,
            RelayView {
                id,
                neighbours: telemetry.neighbours.len(),
                uptime_s: telemetry.uptime_ns as f64 * 1e-9,
                alive,
                last_seen_ns: now_ns,
                changed_rev: rev,
            },
        );
    }

    pub fn on_ooi(&mut self, ooi: &ObjectOfInterest, now_ns: u64) {
        let key = (ooi.robot.0, ooi.id);
        let is_new = !self.oois.contains_key(&key);
        if is_new && self.oois.len() >= MAX_OOIS {
            return;
        }
        let rev = self.bump();
        self.oois.insert(
            key,
            OoiView {
                robot: ooi.robot.0,
                id: ooi.id,
                kind: format!("{:?}", ooi.kind).to_lowercase(),
                status: match ooi.status {
                    OoiStatus::Unconfirmed => "unconfirmed",
                    OoiStatus::Confirmed => "confirmed",
                    OoiStatus::Resolved => "resolved",
                },
                x_m: ooi.x_m,
                y_m: ooi.y_m,
                covariance: ooi.covariance,
                confidence: ooi.confidence,
                frame: crate::foxglove_bridge::pose_frame(ooi.robot.0, ooi.frame),
                first_seen_ns: ooi.first_seen_ns,
                note: ooi.note.clone(),
                changed_rev: rev,
            },
        );
        if is_new {
            self.alert(
                now_ns,
                "new-ooi",
                format!(
                    "robot {} found a {:?} at ({:.1}, {:.1}) m",
                    ooi.robot.0, ooi.kind, ooi.x_m, ooi.y_m
                ),
            );
        }
    }

    /// A global map summary: the version, its geometry and which tiles make it up.
    pub fn on_map_summary(&mut self, summary: &GlobalMapSummary, _now_ns: u64) {
        let rev = self.bump();
        self.global.set_header(
            MapHeader {
                version: summary.version.version,
                digest_hex: summary
                    .version
                    .digest
                    .iter()
                    .map(|b| format!("{b:02x}"))
                    .collect(),
                resolution_m: decimal(summary.resolution_m),
                origin_x_m: 0.0,
                origin_y_m: 0.0,
                tile_side: usize::from(TILE_CELLS),
                submap_count: summary.submap_count,
                constraint_count: summary.constraint_count,
                tiles: summary.tiles.iter().map(|t| [t.tx, t.ty]).collect(),
            },
            rev,
        );
        if self.map.is_none_or(|m| {
            m.version < summary.version.version || m.digest != summary.version.digest
        }) {
            self.map = Some(summary.version);
            self.map_rev = rev;
        }
        let placements: BTreeMap<u16, [f32; 3]> = summary
            .robots
            .iter()
            .map(|p| (p.robot.0, [p.x_m, p.y_m, p.theta_rad]))
            .collect();
        if placements != self.placements {
            self.placements = placements;
            self.placements_rev = rev;
        }
    }

    /// `global_from_local` of each merged robot (x, y, θ), from the master's summary.
    pub fn placements(&self) -> &BTreeMap<u16, [f32; 3]> {
        &self.placements
    }

    /// One global map tile (cells inflated and hash-checked by the decoder).
    /// A tile of the global map; a repeat of the tile the console holds changes nothing
    /// (so browsers are not sent it again).
    pub fn on_map_tile(&mut self, tile: &GlobalMapTile, cells: Vec<u8>, _now_ns: u64) {
        let resolution_m = decimal(tile.resolution_m);
        if self.global.holds(tile.tx, tile.ty, resolution_m, &cells) {
            return;
        }
        let rev = self.bump();
        if let Err(why) = self
            .global
            .set_tile(tile.tx, tile.ty, resolution_m, cells, rev)
        {
            self.malformed += 1;
            tracing::debug!(%why, "map tile refused");
        }
    }

    /// The master's constraint list (merge review); a repeat of the same list changes
    /// nothing.
    pub fn on_constraints(&mut self, list: &ConstraintList, _now_ns: u64) {
        let view = ConstraintsView {
            version: list.version.version,
            digest_hex: digest_hex(&list.version).digest_hex,
            master: list.master.0,
            total: list.total,
            constraints: list
                .constraints
                .iter()
                .map(|c| ConstraintView {
                    id: constraint_id(c.a, c.b),
                    a: [u32::from(c.a.robot.0), c.a.seq],
                    b: [u32::from(c.b.robot.0), c.b.seq],
                    a_from_b: [c.x_m, c.y_m, c.theta_rad],
                    score: c.score,
                    status: status_name(c.status),
                })
                .collect(),
        };
        if self.constraints.as_ref() != Some(&view) {
            self.constraints = Some(view);
            self.constraints_rev = self.bump();
        }
    }

    /// A map mark from a console (this one's own, echoed by the mesh, included).
    pub fn on_mark(&mut self, sender: NodeId, mark: &MapMark, _now_ns: u64) {
        if !self.marks.contains_key(&mark.id) && self.marks.len() >= MAX_MARKS {
            return;
        }
        let rev = self.bump();
        self.marks.insert(
            mark.id,
            MarkView {
                id: mark.id,
                kind: mark_kind_name(mark.kind),
                x_m: mark.x_m,
                y_m: mark.y_m,
                radius_m: mark.radius_m,
                frame: match mark.frame {
                    Frame::Global => "map",
                    Frame::Local => "local",
                },
                for_robot: mark.for_robot.map(|r| r.0),
                taken_by: self.takers.of(mark.id),
                label: mark.label.clone(),
                removed: mark.removed,
                by: sender.to_string(),
                changed_rev: rev,
            },
        );
    }

    /// A master's task split: the takers of goal marks for any robot it names.
    pub fn on_assignment(&mut self, a: &FrontierAssignment, now_ns: u64) {
        let changed = self.takers.on_assignment(a, now_ns);
        self.show_takers(&changed);
    }

    /// Marks `ids` show their takers as of now.
    fn show_takers(&mut self, ids: &BTreeSet<u32>) {
        for id in ids {
            let taken_by = self.takers.of(*id);
            if self.marks.get(id).is_some_and(|m| m.taken_by != taken_by) {
                let rev = self.bump();
                if let Some(m) = self.marks.get_mut(id) {
                    m.taken_by = taken_by;
                    m.changed_rev = rev;
                }
            }
        }
    }

    /// A liveliness token appeared (`true`) or went away.
    pub fn on_alive(&mut self, node: NodeId, alive: bool, now_ns: u64) {
        match node {
            NodeId::Robot(id) => {
                let Some(r) = self.robot_mut(id.0, now_ns, Part::View) else {
                    return;
                };
                r.alive = alive;
                if !alive {
                    r.lost = true;
                    self.alert(
                        now_ns,
                        "robot-lost",
                        format!("robot {} left the mesh", id.0),
                    );
                    if self.master == Some(id.0) {
                        self.master = None;
                        self.master_rev = self.bump();
                    }
                }
            }
            NodeId::Relay(id) => {
                let rev = self.bump();
                let relay = self.relays.entry(id).or_insert_with(|| RelayView {
                    id,
                    neighbours: 0,
                    uptime_s: 0.0,
                    alive,
                    last_seen_ns: now_ns,
                    changed_rev: rev,
                });
                relay.alive = alive;
                relay.changed_rev = rev;
                if !alive {
                    self.alert(now_ns, "relay-lost", format!("relay {id} left the mesh"));
                }
            }
            NodeId::Console(_) | NodeId::Simulator => {}
        }
    }

    /// Marks robots not heard from for `ui.robot_lost_after_ms` as lost (with an alert).
    pub fn tick(&mut self, now_ns: u64) {
        let driven: Vec<f64> = self.robots.values().map(|r| r.driven_m).collect();
        let view = coverage::compute(&self.global, &driven, self.ui.site_area_m2);
        if self.coverage.as_ref() != Some(&view) {
            self.coverage = Some(view);
            self.coverage_rev = self.bump();
        }
        // Links not heard from for a while leave the mesh's picture.
        self.update_partitions(now_ns);
        // Task splits no longer valid show no taker.
        let expired = self.takers.expire(now_ns);
        self.show_takers(&expired);
        let limit_ns = self.ui.robot_lost_after_ms * 1_000_000;
        let newly_lost: Vec<u16> = self
            .robots
            .values()
            .filter(|r| !r.lost && now_ns.saturating_sub(r.last_seen_ns) > limit_ns)
            .map(|r| r.id)
            .collect();
        for id in newly_lost {
            let rev = self.bump();
            if let Some(r) = self.robots.get_mut(&id) {
                r.lost = true;
                r.changed_rev = rev;
            }
            self.alert(
                now_ns,
                "robot-lost",
                format!("robot {id} silent for {} s", limit_ns / 1_000_000_000),
            );
        }
    }

    /// Robots with a scan newer than the one `cursor` last got.
    fn scans_waiting<'a>(&'a self, cursor: &'a Cursor) -> impl Iterator<Item = &'a RobotView> {
        self.robots
            .values()
            .filter(move |r| r.scan_rev > cursor.scan_sent.get(&r.id).copied().unwrap_or(0))
    }

    /// Whether `cursor` is behind: something changed, or a scan is still waiting.
    pub fn has_news_for(&self, cursor: &Cursor) -> bool {
        cursor.rev == 0 || self.rev != cursor.rev || self.scans_waiting(cursor).next().is_some()
    }

    /// The waiting scans that fit in about `budget` bytes, longest-waiting first.
    fn scans_within(&self, cursor: &mut Cursor, budget: usize) -> BTreeMap<u16, Vec<[f32; 2]>> {
        let mut waiting: Vec<(u64, u16)> = self
            .scans_waiting(cursor)
            .map(|r| (cursor.scan_sent.get(&r.id).copied().unwrap_or(0), r.id))
            .collect();
        waiting.sort_unstable();
        let mut left = budget;
        let mut out = BTreeMap::new();
        for (_, id) in waiting {
            let Some(r) = self.robots.get(&id) else {
                continue;
            };
            let cost = scan_json_bytes(r.scan_robot_m.len());
            if cost > left {
                break;
            }
            left -= cost;
            cursor.scan_sent.insert(id, r.scan_rev);
            out.insert(id, r.scan_robot_m.clone());
        }
        out
    }

    /// Everything changed after `cursor`, advancing it. A fresh cursor gets everything.
    pub fn delta_since(&self, cursor: &mut Cursor, now_ns: u64) -> Delta {
        self.delta_within(cursor, now_ns, usize::MAX)
    }

    /// As [`Self::delta_since`], but with at most about `scan_bytes` of scans (the
    /// lowest-priority part: robots whose new scan was waiting longest go first).
    pub fn delta_within(&self, cursor: &mut Cursor, now_ns: u64, scan_bytes: usize) -> Delta {
        let since = cursor.rev;
        let full = since == 0;
        let mut trajectories = BTreeMap::new();
        for (id, r) in &self.robots {
            let sent = cursor.trajectory_len.get(id).copied().unwrap_or(0);
            let len = r.trajectory_map_m.len();
            // A halved (shortened) trajectory is re-sent whole.
            let from = if len < sent { 0 } else { sent };
            if len > from || (len < sent) {
                let points = r.trajectory_map_m[from..]
                    .iter()
                    .map(|&[x, y]| [cm(x), cm(y)])
                    .collect();
                trajectories.insert(*id, (from, points));
            }
            cursor.trajectory_len.insert(*id, len);
        }
        let delta = Delta {
            rev: self.rev,
            now_ns,
            full,
            master: self.master,
            map: if full || self.map_rev > since {
                self.map.as_ref().map(digest_hex)
            } else {
                None
            },
            robots: self
                .robots
                .values()
                .filter(|r| full || r.changed_rev > since)
                .cloned()
                .collect(),
            poses: self
                .robots
                .values()
                .filter(|r| !full && r.changed_rev <= since && r.pose_rev > since)
                .filter_map(|r| r.pose.map(|p| (r.id, display_pose(p))))
                .collect(),
            scans: self.scans_within(cursor, scan_bytes),
            trajectories,
            links: self
                .links
                .values()
                .filter(|l| l.changed_rev > since)
                .cloned()
                .collect(),
            relays: self
                .relays
                .values()
                .filter(|r| r.changed_rev > since)
                .cloned()
                .collect(),
            oois: self
                .oois
                .values()
                .filter(|o| o.changed_rev > since)
                .cloned()
                .collect(),
            alerts: self
                .alerts
                .iter()
                .filter(|a| a.rev > since)
                .cloned()
                .collect(),
            map_image: if full || self.global.header_changed_since(since) {
                self.global.header().cloned()
            } else {
                None
            },
            tiles: self.global.tiles_since(since),
            marks: self
                .marks
                .values()
                .filter(|m| m.changed_rev > since && !(full && m.removed))
                .cloned()
                .collect(),
            constraints: if full || self.constraints_rev > since {
                self.constraints.clone()
            } else {
                None
            },
            coverage: if full || self.coverage_rev > since {
                self.coverage.clone()
            } else {
                None
            },
            partitions: if full || self.partitions_rev > since {
                Some(self.partitions.clone())
            } else {
                None
            },
            placements: if full || self.placements_rev > since {
                Some(self.placements.clone())
            } else {
                None
            },
        };
        cursor.rev = self.rev;
        delta
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use meshslam_wire::{LinkSummary, RobotId};

    use super::*;

    fn status(role: RobotRole) -> Status {
        Status {
            battery_pct: 80.0,
            mode: Mode::Exploring,
            goal_mark: None,
            role,
            carries_relay: false,
            map: None,
            link_summary: vec![LinkSummary {
                peer: NodeId::Relay(1),
                rssi_dbm: -60.0,
                loss: 0.0,
                up: true,
            }],
        }
    }

    fn pose(x: f32) -> PoseEstimate {
        PoseEstimate {
            x_m: x,
            y_m: 0.0,
            theta_rad: 0.0,
            covariance: [0.0; 6],
            frame: Frame::Local,
        }
    }

    #[test]
    fn deltas_carry_only_what_changed() {
        let mut s = MissionState::new(UiConfig::default());
        s.on_status(1, &status(RobotRole::Follower), 1);
        s.on_status(2, &status(RobotRole::Follower), 1);
        let mut cursor = Cursor::default();
        let first = s.delta_since(&mut cursor, 2);
        assert!(first.full);
        assert_eq!(first.robots.len(), 2);
        assert_eq!(first.alerts.len(), 2, "two robot-joined alerts");
        let nothing = s.delta_since(&mut cursor, 3);
        assert!(nothing.robots.is_empty() && nothing.alerts.is_empty() && !nothing.full);
        s.on_pose(2, &pose(1.0), 4);
        let one = s.delta_since(&mut cursor, 5);
        assert_eq!(one.robots.iter().map(|r| r.id).collect::<Vec<_>>(), vec![2]);
        assert_eq!(one.trajectories[&2], (0, vec![[1.0, 0.0]]));
        // The first pose named the frame, so the whole view went; later poses go alone,
        // rounded for display.
        s.on_pose(2, &pose(1.23456), 6);
        let two = s.delta_since(&mut cursor, 7);
        assert!(two.robots.is_empty(), "{:?}", two.robots);
        assert_eq!(two.poses[&2], [1.23, 0.0, 0.0]);
        // A status sends the whole view again (with the pose in it), not a pose entry.
        s.on_status(2, &status(RobotRole::Follower), 8);
        s.on_pose(2, &pose(2.0), 8);
        let three = s.delta_since(&mut cursor, 9);
        assert_eq!(three.robots.len(), 1);
        assert!(three.poses.is_empty());
        assert_eq!(three.robots[0].pose, Some([2.0, 0.0, 0.0]));
    }

    #[test]
    fn scans_wait_for_the_budget_and_go_longest_waiting_first() {
        let mut s = MissionState::new(UiConfig::default());
        let scan = LaserScan::from_ranges_m(-1.0, 0.1, 30.0, &[2.0; 21]).unwrap();
        for id in 1..=3 {
            s.on_scan(id, &scan, 1);
        }
        let one_scan = scan_json_bytes(s.robot(1).unwrap().scan_robot_m.len());
        let mut cursor = Cursor::default();
        // Room for two scans: robots 1 and 2 (all waited equally; by id).
        let d = s.delta_within(&mut cursor, 2, 2 * one_scan + 1);
        assert_eq!(d.scans.keys().copied().collect::<Vec<_>>(), vec![1, 2]);
        // Nothing else changed, but robot 3's scan still waits.
        assert!(s.has_news_for(&cursor));
        let d = s.delta_within(&mut cursor, 3, 0);
        assert!(d.scans.is_empty());
        // Robot 1 sends a new scan; robot 3 has waited longest and goes first.
        s.on_scan(1, &scan, 4);
        let d = s.delta_within(&mut cursor, 5, one_scan);
        assert_eq!(d.scans.keys().copied().collect::<Vec<_>>(), vec![3]);
        let d = s.delta_within(&mut cursor, 6, usize::MAX);
        assert_eq!(d.scans.keys().copied().collect::<Vec<_>>(), vec![1]);
        assert!(!s.has_news_for(&cursor));
    }

    #[test]
    fn reported_radio_links_give_the_mesh_parts_and_a_split_raises_an_alert() {
        let mut s = MissionState::new(UiConfig::default());
        let link = |peer: NodeId| LinkSummary {
            peer,
            rssi_dbm: -60.0,
            loss: 0.0,
            up: true,
        };
        let with_links = |links: Vec<LinkSummary>| Status {
            link_summary: links,
            ..status(RobotRole::Follower)
        };
        let r = |id| NodeId::Robot(RobotId(id));
        // 1 - relay 1 - 2 and 3 - 2: one part.
        s.on_status(1, &with_links(vec![link(NodeId::Relay(1))]), 1);
        s.on_status(2, &with_links(vec![link(NodeId::Relay(1)), link(r(3))]), 1);
        s.on_status(3, &with_links(vec![link(r(2))]), 1);
        assert_eq!(s.partitions().len(), 1, "{:?}", s.partitions());
        assert_eq!(s.partitions()[0].len(), 4);
        assert_eq!(s.links().filter(|l| l.up).count(), 3);
        // Robot 3 loses robot 2 (both say so): two parts, and an alert.
        s.on_status(2, &with_links(vec![link(NodeId::Relay(1))]), 2);
        s.on_status(3, &with_links(vec![]), 2);
        assert_eq!(s.partitions().len(), 2, "{:?}", s.partitions());
        let split = s.alerts().filter(|a| a.kind == "partition").count();
        assert_eq!(split, 1);
        let d = s.delta_since(&mut Cursor::default(), 3);
        assert_eq!(d.partitions.map(|p| p.len()), Some(2));
        // Healed.
        s.on_status(3, &with_links(vec![link(r(2))]), 4);
        assert_eq!(s.partitions().len(), 1);
        assert_eq!(s.alerts().filter(|a| a.kind == "partition").count(), 2);
        // A relay no robot hears any more is not a part of its own (relays report nothing).
        s.on_status(1, &with_links(vec![link(r(2))]), 5);
        s.on_status(2, &with_links(vec![link(r(1)), link(r(3))]), 5);
        assert_eq!(s.partitions().len(), 1, "{:?}", s.partitions());
        assert!(!s.partitions()[0].contains(&"relay-1".to_owned()));
    }

    #[test]
    fn the_masters_placements_go_to_browsers_when_they_change() {
        let mut s = MissionState::new(UiConfig::default());
        let summary = |theta_rad: f32| GlobalMapSummary {
            version: MapVersion {
                version: 3,
                digest: [1; 32],
            },
            master: RobotId(1),
            resolution_m: 0.05,
            submap_count: 2,
            constraint_count: 1,
            tiles: Vec::new(),
            robots: vec![meshslam_wire::RobotPlacement {
                robot: RobotId(2),
                x_m: 4.0,
                y_m: -1.0,
                theta_rad,
            }],
        };
        s.on_map_summary(&summary(0.5), 1);
        let mut cursor = Cursor::default();
        let d = s.delta_since(&mut cursor, 2);
        assert_eq!(d.placements.unwrap()[&2], [4.0, -1.0, 0.5]);
        // A repeat changes nothing; a new placement is sent.
        s.on_map_summary(&summary(0.5), 3);
        assert!(s.delta_since(&mut cursor, 4).placements.is_none());
        s.on_map_summary(&summary(0.7), 5);
        assert_eq!(
            s.delta_since(&mut cursor, 6).placements.unwrap()[&2],
            [4.0, -1.0, 0.7]
        );
    }

    #[test]
    fn trajectory_grows_by_spacing_and_is_sent_incrementally() {
        let mut s = MissionState::new(UiConfig::default());
        let mut cursor = Cursor::default();
        for i in 0..10 {
            s.on_pose(1, &pose(i as f32 * 0.05), i);
        }
        let d = s.delta_since(&mut cursor, 10);
        assert_eq!(d.trajectories[&1].1.len(), 5, "one point per 0.1 m");
        s.on_pose(1, &pose(1.0), 11);
        let d = s.delta_since(&mut cursor, 12);
        assert_eq!(d.trajectories[&1], (5, vec![[1.0, 0.0]]));
    }

    #[test]
    fn master_changes_and_silence_raise_alerts() {
        let mut s = MissionState::new(UiConfig::default());
        s.on_status(1, &status(RobotRole::Master), 0);
        assert_eq!(s.master(), Some(1));
        s.on_status(2, &status(RobotRole::Master), 0);
        assert_eq!(s.master(), Some(2));
        s.tick(10_000_000_000);
        let mut cursor = Cursor::default();
        let d = s.delta_since(&mut cursor, 0);
        let kinds: Vec<&str> = d.alerts.iter().map(|a| a.kind).collect();
        assert_eq!(
            kinds,
            [
                "robot-joined",
                "master-change",
                "robot-joined",
                "master-change",
                "robot-lost",
                "robot-lost"
            ]
        );
        assert!(d.robots.iter().all(|r| r.lost));
        s.on_alive(NodeId::Robot(RobotId(2)), false, 11);
        assert_eq!(s.master(), None);
    }

    #[test]
    fn link_down_and_up_alerts() {
        let mut s = MissionState::new(UiConfig::default());
        let mut link = LinkQuality {
            a: NodeId::Robot(RobotId(1)),
            b: NodeId::Relay(1),
            rssi_dbm: -70.0,
            loss: 0.1,
            latency_ms: 3.0,
            rate_kbps: 1000.0,
            up: true,
        };
        s.on_link(&link, 0);
        link.up = false;
        s.on_link(&link, 1);
        link.up = true;
        s.on_link(&link, 2);
        let d = s.delta_since(&mut Cursor::default(), 3);
        let kinds: Vec<&str> = d.alerts.iter().map(|a| a.kind).collect();
        assert_eq!(kinds, ["link-down", "link-up"]);
        assert_eq!(d.links.len(), 1);
    }

    #[test]
    fn constraint_ids_round_trip_and_bad_ones_are_refused() {
        let a = SubmapId {
            robot: RobotId(1),
            seq: 4,
        };
        let b = SubmapId {
            robot: RobotId(3),
            seq: 17,
        };
        assert_eq!(constraint_id(a, b), "1.4-3.17");
        assert_eq!(parse_constraint_id("1.4-3.17"), Some((a, b)));
        for bad in [
            "3.17-1.4",
            "1.4-1.5",
            "1.4",
            "1.4-3",
            "x.4-3.17",
            "1.4-3.17-2.1",
            "",
        ] {
            assert_eq!(parse_constraint_id(bad), None, "{bad}");
        }
    }

    #[test]
    fn a_constraint_list_is_sent_once_until_it_changes() {
        let mut s = MissionState::new(UiConfig::default());
        let mut cursor = Cursor::default();
        let list = meshslam_wire::samples::constraint_list();
        s.on_constraints(&list, 1);
        let d = s.delta_since(&mut cursor, 2);
        let c = d.constraints.unwrap();
        assert_eq!(c.constraints[0].id, "1.4-3.17");
        assert_eq!(c.constraints[1].status, "outlier_consistency");
        // The master's repeat of the same list changes nothing.
        s.on_constraints(&list, 3);
        assert!(s.delta_since(&mut cursor, 4).constraints.is_none());
        let mut next = list;
        next.constraints[0].status = ConstraintStatus::RejectedByOperator;
        s.on_constraints(&next, 5);
        let d = s.delta_since(&mut cursor, 6);
        assert_eq!(
            d.constraints.unwrap().constraints[0].status,
            "rejected_by_operator"
        );
    }

    #[test]
    fn driven_distance_sums_steps_in_one_frame_and_skips_jumps() {
        let mut s = MissionState::new(UiConfig::default());
        for (i, x) in [0.0, 0.5, 1.0, 1.5, 11.5, 12.0].into_iter().enumerate() {
            s.on_pose(1, &pose(x), i as u64);
        }
        // 3 steps of 0.5 m, a 10 m jump (not driving), one more step.
        assert!((s.robot(1).unwrap().driven_m - 2.0).abs() < 1e-6);
        let mut global = pose(50.0);
        global.frame = Frame::Global;
        s.on_pose(1, &global, 7);
        assert!(
            (s.robot(1).unwrap().driven_m - 2.0).abs() < 1e-6,
            "a frame change is no step"
        );
    }

    #[test]
    fn scans_go_to_browsers_only_when_a_new_one_arrived() {
        let mut s = MissionState::new(UiConfig::default());
        let mut cursor = Cursor::default();
        let scan = LaserScan::from_ranges_m(-1.0, 0.1, 30.0, &[2.0; 21]).unwrap();
        s.on_scan(1, &scan, 1);
        let d = s.delta_since(&mut cursor, 2);
        assert_eq!(d.scans[&1].len(), 21);
        s.on_pose(1, &pose(1.0), 3);
        let d = s.delta_since(&mut cursor, 4);
        assert_eq!(d.robots.len(), 1);
        assert!(d.scans.is_empty(), "a pose does not re-send the scan");
        let json = serde_json::to_string(&d.robots[0]).unwrap();
        assert!(!json.contains("scan"), "{json}");
    }
}
