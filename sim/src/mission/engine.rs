//! The lockstep engine: one fixed tick at a time, every robot's physics, sensors and
//! agent core (`meshslam_agent::node::RobotNode`), then the simulated mesh.
//!
//! Per tick `k` (simulated time `k · tick`):
//! 1. scenario events due now (kills stop a robot's agent, restarts start a fresh one,
//!    moves put a relay elsewhere);
//! 2. each live robot's agent gives its wheel command (`RobotNode::motion`; a killed
//!    robot stands still); the differential drives move the robots with collisions
//!    against the walls and each other, one after the other in robot-id order
//!    (`crate::robot::step_robots`);
//! 3. each live robot's sensors read the world and the other robots' bodies at the new
//!    poses (odometry and gyro every tick, laser, sonar and camera at their rates) →
//!    `RobotNode::on_sensors`;
//! 4. the relay carrier's breadcrumb policy may drop a relay here (`super::relays`);
//!    the radio model and the scenario give this tick's links and topology; liveliness
//!    changes go to the agents (`on_liveliness`);
//! 5. each agent's `poll` goes into the mesh, and the console's map marks when due
//!    (`super::marks`: the site's danger zones, at the start and every 5 s); whatever the
//!    mesh delivers by now goes to its receivers (`on_message`), the console's included.
//!
//! Nothing reads a clock or an unseeded RNG: the same arguments give the same bytes.

use std::collections::BTreeMap;

use anyhow::Context;
use meshslam_agent::command::TeleopLimits;
use meshslam_agent::config::Rates;
use meshslam_agent::drive::{Motion, OdometrySample};
use meshslam_agent::node::objects::CameraModel;
use meshslam_agent::node::{NodeOptions, RobotNode, SensorInput};
use meshslam_slam::Pose2;
use meshslam_slam::options::SlamOptions;
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    AnyMessage, CameraBlob, LinkSummary, MissionId, NodeId, ObjectOfInterest, RobotId,
};
use meshslam_wire::{OoiKind, decode_any};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use zenoh::key_expr::OwnedKeyExpr;

use super::marks::{DangerTally, MarkPublisher, briefed_marks};
use super::net::{NetNode, NetOptions, SimNet};
use super::relays::{Breadcrumbs, Carrier, RadioLink, RelayOptions};
use crate::impair::feed::{FEED_VERSION, FeedLink, LinkFeed};
use crate::metrics::ate::StampedPose;
use crate::radio::RadioConfig;
use crate::robot::{DiffDrive, DiffDriveParams, Scene, VelocityCommand, step_robots};
use crate::scenario::{Action, Scenario, ScenarioPlayer};
use crate::sensors::{
    CameraParams, Gyro, GyroParams, LaserParams, Odometry, OdometryParams, SonarParams,
    camera_detections, laser_scan, sonar_ring,
};
use crate::world::ObjectOfInterest as TrueObject;
use crate::world::{ObjectKind, Site, StartRule, deploy};

/// Everything the engine needs besides the site.
#[derive(Debug, Clone)]
pub struct EngineConfig {
    pub robots: u16,
    pub seed: u64,
    pub duration_ns: u64,
    pub tick_ns: u64,
    /// Ticks between laser scans, sonar readings, camera images.
    pub laser_every: u64,
    pub sonar_every: u64,
    pub camera_every: u64,
    pub laser: LaserParams,
    pub sonar: Option<SonarParams>,
    pub camera: CameraParams,
    pub drive: DiffDriveParams,
    pub odometry: OdometryParams,
    pub gyro: GyroParams,
    pub radio: RadioConfig,
    pub net: NetOptions,
    pub slam: SlamOptions,
    pub scenario: Option<Scenario>,
    /// Relays robot-1 carries and drops, and the planner after the mission.
    pub relays: RelayOptions,
    /// The agents follow the master's frontier assignment (`autonomy.master_assignment`).
    pub master_assignment: bool,
    /// The console marks the site's danger zones at the start (`super::marks`).
    pub danger_marks: bool,
    /// How much each danger-zone disc is grown (None: the farthest a robot starts from
    /// home).
    pub danger_margin_m: Option<f64>,
}

pub const MISSION: &str = "sim";

/// One simulated robot: body, sensors, its agent core and ground truth.
#[derive(Debug)]
pub struct SimRobot {
    pub id: RobotId,
    pub name: String,
    pub start: Pose2,
    pub drive: DiffDrive,
    pub odometry: Odometry,
    pub gyro: Gyro,
    pub rng: ChaCha8Rng,
    pub node: Option<RobotNode>,
    pub options: NodeOptions,
    pub camera_model: CameraModel,
    /// Ground-truth poses at every tick.
    pub truth: Vec<StampedPose>,
    /// Ground-truth ids of objects the camera saw.
    pub seen_objects: BTreeMap<u32, u64>,
    pub restarts: u32,
    /// Trajectories of agents that were killed (their SLAM state is lost on restart).
    pub lost_trajectories: Vec<Vec<(u64, Pose2)>>,
}

/// What the console (the operator's station at home) received.
#[derive(Debug, Default)]
pub struct ConsoleView {
    pub poses: BTreeMap<u16, u64>,
    pub statuses: BTreeMap<u16, u64>,
    /// Statuses that reported at least one radio link (the mesh topology the console
    /// draws).
    pub statuses_with_links: BTreeMap<u16, u64>,
    pub objects: BTreeMap<(u16, u32), ObjectOfInterest>,
    pub rejected: u64,
}

/// The whole simulated mission.
#[derive(Debug)]
pub struct Engine {
    pub config: EngineConfig,
    pub site: Site,
    pub robots: Vec<SimRobot>,
    /// Relay positions (fixed routers), `relay-1..`.
    pub relays_m: Vec<[f64; 2]>,
    pub console_m: [f64; 2],
    pub net: SimNet,
    pub console: ConsoleView,
    pub scenario: Option<ScenarioPlayer>,
    pub tick: u64,
    pub events_applied: Vec<(u64, String)>,
    /// The relay carrier's drops (robot-1; `None` when it carries none).
    pub breadcrumbs: Option<Breadcrumbs>,
    /// The console's map marks (the site's danger zones when `config.danger_marks`).
    pub marks: MarkPublisher,
    /// Per robot: ground truth against the site's danger zones (over restarts too).
    pub danger: Vec<DangerTally>,
    /// Where the messages that reach the console also go (the served web UI).
    pub console_tap: Option<ConsoleTap>,
}

/// Receives every message that reaches the console node (key, encoded envelope): the
/// mission hands them to a real `meshslam-console` serving the operator's UI. It must not
/// block, and nothing it does feeds back into the simulation (the report stays a function
/// of the seed).
pub struct ConsoleTap(pub Box<TapFn>);

/// The tap's function: key expression, encoded envelope.
pub type TapFn = dyn FnMut(&str, &[u8]) + Send;

impl std::fmt::Debug for ConsoleTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ConsoleTap")
    }
}

/// Names of the mesh nodes in index order: robots, relays (standing, then carried), the
/// console.
pub fn node_names(robots: u16, relays: usize) -> Vec<String> {
    let mut names: Vec<String> = (1..=robots).map(|r| format!("robot-{r}")).collect();
    names.extend((1..=relays).map(|r| format!("relay-{r}")));
    names.push("console-0".into());
    names
}

/// Start poses by the deployment rule (`crate::world::starts`: the site's explicit starts,
/// else abreast at home facing into the site); a robot moved off its slot is logged.
fn start_poses(site: &Site, n: usize, radius_m: f64) -> anyhow::Result<Vec<Pose2>> {
    let d = deploy(&site.world, &site.marks, n, radius_m, StartRule::default())
        .with_context(|| format!("start poses on {}", site.name))?;
    for &(i, moved_m) in &d.shifted {
        tracing::warn!(
            robot = i + 1,
            moved_m,
            "start slot blocked: moved along the line or to a row behind"
        );
    }
    Ok(d.poses)
}

fn subscriptions(keys: &[String]) -> anyhow::Result<Vec<OwnedKeyExpr>> {
    keys.iter()
        .map(|k| {
            OwnedKeyExpr::autocanonize(k.clone())
                .map_err(|e| anyhow::anyhow!("subscription {k}: {e}"))
        })
        .collect()
}

fn blob_of(kind: ObjectKind, points: &[[f64; 2]], width_m: f64) -> CameraBlob {
    #[allow(clippy::cast_possible_truncation)]
    CameraBlob {
        kind: match kind {
            ObjectKind::Victim => OoiKind::Victim,
            ObjectKind::Hazard => OoiKind::Hazard,
        },
        edge_points_px: points.iter().map(|p| [p[0] as f32, p[1] as f32]).collect(),
        object_width_m: width_m as f32,
    }
}

/// Moves every robot one tick `k` under its command (`commands[i]` for `robots[i]`),
/// among the grid and each other ([`step_robots`]: one after the other in robot-id
/// order), records the ground truth, then reads the sensors of each robot `i` with
/// `sense[i]` at its new pose, seeing the others where they ended: odometry and gyro every
/// tick, laser, sonar and camera at their rates (in that order: the robot's RNG stream
/// depends on it). The one place where robots move, for the lockstep and the real-time
/// mission.
/// The mesh name of radio node `i` among `names` (robots first, then the relays, the
/// console last) for a mission of `robots` robots.
fn node_ids(names: usize) -> impl Fn(usize, usize) -> NodeId {
    move |i: usize, robots: usize| -> NodeId {
        if i < robots {
            #[allow(clippy::cast_possible_truncation)]
            NodeId::Robot(RobotId(i as u16 + 1))
        } else if i + 1 < names {
            #[allow(clippy::cast_possible_truncation)]
            NodeId::Relay((i - robots) as u16 + 1)
        } else {
            NodeId::Console(0)
        }
    }
}

fn move_and_sense(
    robots: &mut [SimRobot],
    site: &Site,
    cfg: &EngineConfig,
    k: u64,
    commands: &[VelocityCommand],
    sense: &[bool],
) -> Vec<Option<SensorInput>> {
    let dt_s = cfg.tick_ns as f64 * 1e-9;
    let mut drives: Vec<&mut DiffDrive> = robots.iter_mut().map(|r| &mut r.drive).collect();
    let bodies = step_robots(&site.world, &mut drives, commands, dt_s);
    robots
        .iter_mut()
        .zip(sense)
        .enumerate()
        .map(|(i, (r, &sense))| {
            r.truth.push(StampedPose {
                stamp_ns: k * cfg.tick_ns,
                pose: r.drive.pose(),
            });
            let scene = Scene::new(&site.world, &bodies, i);
            sense.then(|| sense_one(r, &scene, &site.marks.objects, cfg, k))
        })
        .collect()
}

/// Robot `r`'s sensors at tick `k` at its true pose in `scene`.
fn sense_one(
    r: &mut SimRobot,
    scene: &Scene<'_>,
    objects: &[TrueObject],
    cfg: &EngineConfig,
    k: u64,
) -> SensorInput {
    let now_ns = k * cfg.tick_ns;
    let dt_s = cfg.tick_ns as f64 * 1e-9;
    let pose = r.drive.pose();
    let odom = r.odometry.read(&pose, now_ns, &mut r.rng);
    let gyro = r.gyro.read(r.drive.omega_radps(), dt_s, now_ns, &mut r.rng);
    let mut input = SensorInput {
        odometry: Some(OdometrySample {
            odometry: odom,
            v_mps: r.drive.v_mps(),
            omega_radps: r.drive.omega_radps(),
        }),
        gyro: Some(gyro),
        ..SensorInput::default()
    };
    if k.is_multiple_of(cfg.laser_every.max(1)) {
        input.scan = Some(laser_scan(scene, &pose, &cfg.laser, now_ns, &mut r.rng));
    }
    if let Some(sonar) = &cfg.sonar
        && k.is_multiple_of(cfg.sonar_every.max(1))
    {
        input.sonar = Some(sonar_ring(scene, &pose, sonar, now_ns, &mut r.rng));
    }
    if k.is_multiple_of(cfg.camera_every.max(1)) {
        let seen = camera_detections(scene, &pose, objects, &cfg.camera, now_ns, &mut r.rng);
        for d in &seen {
            *r.seen_objects.entry(d.truth_id).or_insert(0) += 1;
        }
        input.blobs = seen
            .iter()
            .map(|d| blob_of(d.kind, &d.edge_points_px, d.object_width_m))
            .collect();
    }
    input
}

impl Engine {
    /// Builds the mission: robots abreast at home facing into the site ([`deploy`]), the
    /// standing relays ([`RelayOptions::standing`]) at the docks (or home), the relays
    /// robot-1 carries (inactive until dropped), the console at home.
    pub fn new(config: EngineConfig, site: Site) -> anyhow::Result<Self> {
        let standing = config.relays.standing;
        Self::with_relays(config, site, standing)
    }

    /// [`Self::new`] with `relays` fixed relays, at the site's docks in turn (home when it
    /// has none); scenario node names come from [`node_names`] with the same count.
    pub fn with_relays(config: EngineConfig, site: Site, relays: usize) -> anyhow::Result<Self> {
        let n = usize::from(config.robots);
        let starts = start_poses(&site, n, config.drive.radius_m)?;
        let mission = MissionId::new(MISSION).context("mission id")?;
        let home = site.marks.home;
        let margin_m = config.danger_margin_m.unwrap_or_else(|| {
            starts
                .iter()
                .map(|p| (p.x_m - home.x_m).hypot(p.y_m - home.y_m))
                .fold(0.0, f64::max)
        });
        let marks = MarkPublisher::new(
            mission.clone(),
            if config.danger_marks {
                briefed_marks(&site.marks.danger_zones, &home, margin_m)
            } else {
                Vec::new()
            },
        );
        let docks = &site.marks.docks;
        let relays_m: Vec<[f64; 2]> = (0..relays)
            .map(|i| docks.get(i % docks.len().max(1)).copied().unwrap_or(home))
            .map(|p| [p.x_m, p.y_m])
            .collect();
        let carried = if n > 0 {
            config.relays.carried as usize
        } else {
            0
        };
        let names = node_names(config.robots, relays_m.len() + carried);
        let camera_model = CameraModel {
            intrinsics: config.camera.intrinsics(),
            robot_from_camera: config.camera.robot_from_camera,
            pixel_noise_std_px: config.camera.pixel_noise_std_px,
        };
        let mut robots = Vec::with_capacity(n);
        let mut net_nodes = Vec::with_capacity(names.len());
        for (i, start) in starts.into_iter().enumerate() {
            #[allow(clippy::cast_possible_truncation)]
            let id = RobotId(i as u16 + 1);
            let options = NodeOptions {
                robot: id,
                mission: mission.clone(),
                may_be_master: true,
                receive_peer_scans: false,
                // Robot 1 carries a relay: it routes for the others.
                carries_relay: i == 0,
                explore_at_start: true,
                steerable: true,
                teleop: TeleopLimits {
                    max_speed_mps: config.drive.max_speed_mps,
                    max_turn_radps: config.drive.max_yaw_rate_radps,
                    max_horizon_ns: 500_000_000,
                },
                rates: Rates::default(),
                slam: config.slam.clone(),
                seed: config.seed.wrapping_mul(1000).wrapping_add(u64::from(id.0)),
                master_assignment: config.master_assignment,
            };
            let mut node = RobotNode::new(options.clone());
            node.set_camera(camera_model);
            net_nodes.push(NetNode {
                name: names[i].clone(),
                router: options.carries_relay,
                subscriptions: subscriptions(&node.subscriptions())?,
            });
            robots.push(SimRobot {
                id,
                name: names[i].clone(),
                start,
                drive: DiffDrive::new(config.drive, start),
                odometry: Odometry::new(config.odometry, start),
                gyro: Gyro::new(config.gyro),
                rng: ChaCha8Rng::seed_from_u64(
                    config.seed.wrapping_mul(7919).wrapping_add(u64::from(id.0)),
                ),
                node: Some(node),
                options,
                camera_model,
                truth: Vec::new(),
                seen_objects: BTreeMap::new(),
                restarts: 0,
                lost_trajectories: Vec::new(),
            });
        }
        for name in &names[n..names.len() - 1] {
            net_nodes.push(NetNode {
                name: name.clone(),
                router: true,
                subscriptions: Vec::new(),
            });
        }
        net_nodes.push(NetNode {
            name: "console-0".into(),
            router: false,
            // What a real console takes from the mesh (scans aside): the report's figures
            // and the served UI's picture.
            subscriptions: subscriptions(&[
                keys::all_ooi(&mission),
                keys::all_robots(&mission, Topic::Pose),
                keys::all_robots(&mission, Topic::Status),
                keys::global_map_all(&mission),
                keys::constraint_list(&mission),
            ])?,
        });
        let mut net = SimNet::new(net_nodes, config.radio.clone(), config.net, config.seed)
            .context("radio model")?;
        let slots: Vec<usize> = (n + relays_m.len()..names.len() - 1).collect();
        for &slot in &slots {
            net.set_active(slot, false);
        }
        let breadcrumbs = if slots.is_empty() {
            None
        } else {
            Some(Breadcrumbs::new(&config.relays, 0, slots)?)
        };
        let scenario = match &config.scenario {
            Some(s) => {
                anyhow::ensure!(
                    s.nodes == names,
                    "scenario resolved against nodes {:?}, the mission has {:?}",
                    s.nodes,
                    names
                );
                Some(ScenarioPlayer::new(s.clone()))
            }
            None => None,
        };
        Ok(Self {
            config,
            site,
            robots,
            relays_m,
            console_m: [home.x_m, home.y_m],
            net,
            console: ConsoleView::default(),
            scenario,
            tick: 0,
            events_applied: Vec::new(),
            breadcrumbs,
            marks,
            danger: vec![DangerTally::default(); n],
            console_tap: None,
        })
    }

    pub fn now_ns(&self) -> u64 {
        self.tick * self.config.tick_ns
    }

    pub fn total_ticks(&self) -> u64 {
        self.config.duration_ns / self.config.tick_ns.max(1)
    }

    pub fn finished(&self) -> bool {
        self.tick > self.total_ticks()
    }

    fn apply_events(&mut self, now_ns: u64) {
        let Some(player) = self.scenario.as_mut() else {
            return;
        };
        let events: Vec<Action> = player
            .advance(now_ns)
            .iter()
            .map(|e| e.action.clone())
            .collect();
        let n = self.robots.len();
        for action in events {
            self.events_applied.push((now_ns, format!("{action:?}")));
            match action {
                Action::Kill { node } if node < n => {
                    let r = &mut self.robots[node];
                    if let Some(old) = r.node.take() {
                        r.lost_trajectories.push(old.mapping().slam().trajectory());
                    }
                    self.net.forget(node);
                }
                Action::Restart { node } if node < n => {
                    let r = &mut self.robots[node];
                    if r.node.is_none() {
                        // A fresh agent: its local frame starts where the robot is now.
                        let mut fresh = RobotNode::new(r.options.clone());
                        fresh.set_camera(r.camera_model);
                        r.node = Some(fresh);
                        r.restarts += 1;
                        r.start = r.drive.pose();
                        r.odometry = Odometry::new(self.config.odometry, r.start);
                        r.truth.clear();
                    }
                }
                Action::Kill { node } => self.net.forget(node),
                _ => {}
            }
        }
    }

    fn positions_m(&self) -> Vec<[f64; 2]> {
        let mut p: Vec<[f64; 2]> = self
            .robots
            .iter()
            .map(|r| {
                let q = r.drive.pose();
                [q.x_m, q.y_m]
            })
            .collect();
        p.extend(self.relays_m.iter().copied());
        if let Some(b) = &self.breadcrumbs {
            let carrier_m = p[b.carrier()];
            p.extend(b.slot_positions_m(carrier_m));
        }
        p.push(self.console_m);
        if let Some(s) = &self.scenario {
            for (i, q) in p.iter_mut().enumerate() {
                if let Some(o) = s.state().position_override(i) {
                    *q = o;
                }
            }
        }
        p
    }

    /// Runs one tick.
    pub fn step(&mut self) -> anyhow::Result<()> {
        let now_ns = self.now_ns();
        self.apply_events(now_ns);
        let k = self.tick;
        let commands: Vec<VelocityCommand> = self
            .robots
            .iter_mut()
            .map(
                |r| match r.node.as_mut().map_or(Motion::Stop, |n| n.motion(now_ns)) {
                    Motion::Twist { v_mps, omega_radps } => VelocityCommand { v_mps, omega_radps },
                    Motion::Stop | Motion::Autonomous => VelocityCommand::default(),
                },
            )
            .collect();
        // A killed robot's body still stands in the way; it senses nothing.
        let sense: Vec<bool> = self.robots.iter().map(|r| r.node.is_some()).collect();
        let inputs = move_and_sense(
            &mut self.robots,
            &self.site,
            &self.config,
            k,
            &commands,
            &sense,
        );
        for (r, input) in self.robots.iter_mut().zip(inputs) {
            if let (Some(node), Some(input)) = (r.node.as_mut(), input) {
                node.on_sensors(&input);
            }
        }
        self.tally_danger();
        let positions = self.positions_m();
        if let Some(crumbs) = self.breadcrumbs.as_mut() {
            let link = RadioLink {
                config: &self.config.radio,
                env: &self.site.world,
            };
            let console = positions.len() - 1;
            if let Some(carrier) = Carrier::of(&self.robots[crumbs.carrier()])
                && let Some(drop) =
                    crumbs.tick(now_ns, &carrier, &positions, console, &mut self.net, &link)
            {
                self.events_applied.push((
                    now_ns,
                    format!(
                        "Drop {{ relay: {:?}, by: {:?}, at_m: [{:.2}, {:.2}] }}",
                        drop.name, drop.by, drop.position_m[0], drop.position_m[1]
                    ),
                ));
            }
        }
        self.update_radio(now_ns)?;
        let names = self.net.nodes().len();
        let node_id = node_ids(names);
        let n = self.robots.len();
        self.report_radio_links(n, &node_id);
        for (observer, subject, alive) in self.net.liveliness_changes() {
            if observer < n
                && let Some(node) = self.robots[observer].node.as_mut()
            {
                node.on_liveliness(now_ns, node_id(subject, n), alive);
            }
        }
        for i in 0..n {
            let out = match self.robots[i].node.as_mut() {
                Some(node) => node.poll(now_ns),
                None => continue,
            };
            for o in out {
                self.net.publish(now_ns, i, &o);
            }
        }
        for o in self.marks.due(now_ns)? {
            // The served console shows the marks its simulated self placed.
            if let Some(tap) = &mut self.console_tap {
                (tap.0)(&o.key, &o.bytes);
            }
            self.net.publish(now_ns, names - 1, &o);
        }
        for d in self.net.due(now_ns) {
            if d.to < n {
                if let Some(node) = self.robots[d.to].node.as_mut()
                    && let Err(err) = node.on_message(now_ns, &d.key, &d.bytes)
                {
                    tracing::trace!(%err, "message rejected");
                }
            } else if d.to + 1 == names {
                self.console_receive(&d.bytes);
                if let Some(tap) = &mut self.console_tap {
                    (tap.0)(&d.key, &d.bytes);
                }
            }
        }
        self.tick += 1;
        Ok(())
    }

    /// Every robot's tick against the site's danger zones (ground truth).
    fn tally_danger(&mut self) {
        let zones = &self.site.marks.danger_zones;
        for (r, t) in self.robots.iter().zip(&mut self.danger) {
            t.tick(
                zones,
                &r.drive.pose(),
                self.config.drive.radius_m,
                self.config.tick_ns,
            );
        }
    }

    /// Every robot's radio reports its current neighbours to its agent, which sends them
    /// in its status: what a mesh radio's driver tells a real robot
    /// (`RobotNode::set_radio_links`).
    fn report_radio_links(&mut self, robots: usize, node_id: &dyn Fn(usize, usize) -> NodeId) {
        for i in 0..robots {
            if let Some(links) = self.radio_links(i, robots, node_id)
                && let Some(node) = self.robots[i].node.as_mut()
            {
                node.set_radio_links(links);
            }
        }
    }

    /// What robot `i`'s radio reports: the up links of this tick's link table to active
    /// nodes. `None` before the radio model has a table.
    fn radio_links(
        &self,
        i: usize,
        robots: usize,
        node_id: &dyn Fn(usize, usize) -> NodeId,
    ) -> Option<Vec<LinkSummary>> {
        let table = self.net.links()?;
        let nodes = table.node_count();
        if i >= nodes {
            return None;
        }
        Some(
            (0..nodes)
                .filter(|&j| j != i && self.net.is_active(j))
                .filter_map(|j| {
                    let l = table.get(i, j)?;
                    #[allow(clippy::cast_possible_truncation)]
                    l.up.then(|| LinkSummary {
                        peer: node_id(j, robots),
                        rssi_dbm: l.rssi_dbm as f32,
                        loss: l.loss.clamp(0.0, 1.0) as f32,
                        up: true,
                    })
                })
                .collect(),
        )
    }

    /// This tick's link table as a [`LinkFeed`] numbered `seq`: every pair of active
    /// nodes, by name (what `impair-follow` applies to a compose mission's containers).
    /// `None` before the radio model has a table.
    pub fn link_feed(&self, seq: u64) -> Option<LinkFeed> {
        let table = self.net.links()?;
        let nodes = self.net.nodes();
        let active: Vec<usize> = (0..table.node_count().min(nodes.len()))
            .filter(|&i| self.net.is_active(i))
            .collect();
        let mut links = Vec::with_capacity(active.len() * active.len() / 2);
        for (k, &i) in active.iter().enumerate() {
            for &j in &active[k + 1..] {
                if let Some(l) = table.get(i, j) {
                    links.push(FeedLink {
                        a: nodes[i].name.clone(),
                        b: nodes[j].name.clone(),
                        up: l.up,
                        rssi_dbm: l.rssi_dbm,
                        loss: l.loss.clamp(0.0, 1.0),
                        rate_kbps: if l.up { l.rate_kbps.max(0.0) } else { 0.0 },
                        latency_ms: l.latency_ms.max(0.0),
                    });
                }
            }
        }
        Some(LinkFeed {
            version: FEED_VERSION,
            seq,
            stamp_ns: self.now_ns(),
            nodes: active.iter().map(|&i| nodes[i].name.clone()).collect(),
            links,
        })
    }

    /// This tick's links and topology from the radio model (and the scenario).
    fn update_radio(&mut self, now_ns: u64) -> anyhow::Result<()> {
        let positions = self.positions_m();
        let default_state;
        let state = match &self.scenario {
            Some(s) => s.state(),
            None => {
                default_state = crate::scenario::ScenarioState::new(positions.len());
                &default_state
            }
        };
        self.net
            .update(now_ns, &self.site.world, &positions, state)
            .context("radio tick")
    }

    /// One tick for agents that live elsewhere (the real-time mission's agents over the
    /// sensor bus): the robots move under `commands` (one per robot), every robot's
    /// sensors read the world, the radio model gives this tick's links. The simulated
    /// mesh carries nothing (the agents use real sessions); no scenario.
    pub fn step_external(
        &mut self,
        commands: &[VelocityCommand],
    ) -> anyhow::Result<Vec<SensorInput>> {
        anyhow::ensure!(
            commands.len() == self.robots.len(),
            "{} commands for {} robots",
            commands.len(),
            self.robots.len()
        );
        let now_ns = self.now_ns();
        let k = self.tick;
        let sense = vec![true; self.robots.len()];
        let mut inputs: Vec<SensorInput> = move_and_sense(
            &mut self.robots,
            &self.site,
            &self.config,
            k,
            commands,
            &sense,
        )
        .into_iter()
        .flatten()
        .collect();
        self.tally_danger();
        self.update_radio(now_ns)?;
        // The agents hear their radio's links through the sensor bus.
        let node_id = node_ids(self.net.nodes().len());
        let robots = self.robots.len();
        for (i, input) in inputs.iter_mut().enumerate() {
            input.radio_links = self.radio_links(i, robots, &node_id);
        }
        self.tick += 1;
        Ok(inputs)
    }

    /// Takes one message that reached the console.
    pub fn console_receive(&mut self, bytes: &[u8]) {
        let Ok((header, message)) = decode_any(bytes) else {
            self.console.rejected += 1;
            return;
        };
        let NodeId::Robot(robot) = header.sender else {
            return;
        };
        match message {
            AnyMessage::PoseEstimate(_) => *self.console.poses.entry(robot.0).or_insert(0) += 1,
            AnyMessage::Status(s) => {
                *self.console.statuses.entry(robot.0).or_insert(0) += 1;
                if !s.link_summary.is_empty() {
                    *self.console.statuses_with_links.entry(robot.0).or_insert(0) += 1;
                }
            }
            AnyMessage::ObjectOfInterest(o) => {
                self.console.objects.insert((o.robot.0, o.id), o);
            }
            _ => {}
        }
    }
}
