//! The agent's configuration: built-in defaults < TOML file (`--config`) < flags.

use std::path::PathBuf;

use meshslam_relay::config::{MeshArgs, check_mission};
use meshslam_relay::error::ConfigError;
use meshslam_relay::layers;
use meshslam_relay::mesh::{MeshConfig, robot_region_name};
use meshslam_slam::ooi::CameraIntrinsics;
use meshslam_slam::pose::Pose2;
use serde::{Deserialize, Serialize};

use crate::node::objects::CameraModel;

/// Effective agent configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AgentConfig {
    /// This robot's number, unique within the mission.
    pub robot_id: u16,
    /// Mission name: the key-expression namespace shared by every node of one mission.
    pub mission: String,
    /// Whether this robot may be elected master (merges sub-maps). A master candidate also
    /// listens to every robot's scans and odometry.
    pub may_be_master: bool,
    /// The robot carries a relay: its session runs as a Zenoh router so other robots'
    /// traffic passes through it.
    pub carries_relay: bool,
    /// Start exploring (the drive's own plan) at once; otherwise idle until commanded.
    pub explore_at_start: bool,
    /// Subscribe to every other robot's raw scans and odometry (monitoring, the
    /// centralised mode). Off by default: on a 115.2 kbit/s radio the other robots' raw
    /// scans alone would fill this robot's link; sub-maps carry what the merge needs.
    pub receive_peer_scans: bool,
    pub rates: Rates,
    pub drive: DriveConfig,
    pub teleop: TeleopConfig,
    /// Capacity of the bounded inbound queue between Zenoh's callbacks and the agent.
    pub ingest_queue: usize,
    pub mesh: MeshConfig,
    /// Outbound bandwidth budget of this robot.
    pub budget: BudgetConfig,
    /// Directory of the on-disk sub-map store (own and received sub-maps survive a
    /// restart); none: sub-maps live in memory only.
    pub store_dir: Option<PathBuf>,
    /// With a store: most KiB of held sub-maps' compressed chunks kept in memory (least
    /// recently used evicted; the rest is read back from the store when a peer or the
    /// merge needs it).
    pub store_cache_kib: u64,
    pub autonomy: AutonomyConfig,
    /// The camera that sees objects of interest (`[camera]`); absent: camera blobs are
    /// ignored. The simulator passes its own model instead (`RunOptions::camera`).
    pub camera: Option<CameraConfig>,
}

/// A pinhole camera with its principal point at the image centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub width_px: u32,
    pub height_px: u32,
    /// Horizontal field of view.
    pub hfov_deg: f64,
    /// `robot_from_camera`: x, y (m), θ (rad).
    pub robot_from_camera: [f64; 3],
    /// Pixel noise of the blob edge points (1 σ).
    pub pixel_noise_std_px: f64,
}

impl CameraConfig {
    /// The model the object locator uses.
    pub fn model(&self) -> CameraModel {
        let [x, y, theta] = self.robot_from_camera;
        CameraModel {
            intrinsics: CameraIntrinsics::from_fov(
                self.width_px,
                self.height_px,
                self.hfov_deg.to_radians(),
            ),
            robot_from_camera: Pose2::new(x, y, theta),
            pixel_noise_std_px: self.pixel_noise_std_px,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("camera.width_px", self.width_px),
            ("camera.height_px", self.height_px),
        ] {
            if !(1..=16_384).contains(&v) {
                return Err(ConfigError::invalid(
                    key,
                    format!("{v} is outside 1 ..= 16384"),
                ));
            }
        }
        if !(self.hfov_deg.is_finite() && self.hfov_deg > 0.0 && self.hfov_deg < 180.0) {
            return Err(ConfigError::invalid(
                "camera.hfov_deg",
                format!("{} is outside (0, 180)", self.hfov_deg),
            ));
        }
        if self.robot_from_camera.iter().any(|v| !v.is_finite()) {
            return Err(ConfigError::invalid(
                "camera.robot_from_camera",
                "must be finite",
            ));
        }
        if !(self.pixel_noise_std_px.is_finite()
            && (0.0..=100.0).contains(&self.pixel_noise_std_px))
        {
            return Err(ConfigError::invalid(
                "camera.pixel_noise_std_px",
                format!("{} is outside 0 ..= 100", self.pixel_noise_std_px),
            ));
        }
        Ok(())
    }
}

/// Exploration options of the agent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutonomyConfig {
    /// Take part in the master's frontier assignment (the task split over the global
    /// map): as master compute and publish it, as follower drive to the assigned frontier
    /// while the assignment is fresh. False (the default): always split the tasks alone on
    /// the local map. Off by default because on the default mission it explored less than
    /// the robots alone (71.5 % vs 75.8 % coverage, seed 1; docs/benchmarks.md): the master's
    /// map lags the robots' own, so assigned frontiers are often explored already. The
    /// operator's goal marks for any robot are handed out by the master either way.
    pub master_assignment: bool,
}

/// The outbound bandwidth budget: a token bucket over encoded message bytes. Control
/// traffic (commands, status, the sub-map index) always goes; the other classes are
/// dropped from the bottom when the bucket runs low: raw sensor data first, then
/// sub-map traffic (fetched again later), poses last.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BudgetConfig {
    /// Sustained rate of encoded messages. The default fits a 115.2 kbit/s serial radio
    /// (14 400 bytes/s raw) with room for Zenoh, TCP/IP framing and keep-alives: 12 000
    /// bytes/s of messages, 83 % of the link.
    pub bytes_per_s: u64,
    /// Bucket size (the largest burst); must hold one sub-map chunk.
    pub burst_bytes: u64,
}

impl Default for BudgetConfig {
    fn default() -> Self {
        Self {
            bytes_per_s: 12_000,
            burst_bytes: 24 * 1024,
        }
    }
}

/// Publish rates in hertz (0 turns a stream off).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    pub scan_hz: f64,
    pub odom_hz: f64,
    pub gyro_hz: f64,
    pub pose_hz: f64,
    pub status_hz: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            scan_hz: 10.0,
            odom_hz: 20.0,
            gyro_hz: 20.0,
            pose_hz: 10.0,
            status_hz: 1.0,
        }
    }
}

/// Where sensor data comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DriveKind {
    /// The built-in seeded robot looping in an analytic room.
    Synthetic,
    /// A recorded CARMEN log (`drive.file`).
    Replay,
    /// The simulator's sensor bus (`drive.bus_connect`): sensor frames in, wheel commands
    /// out, on a second Zenoh session that link impairment never touches.
    Bus,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    pub kind: DriveKind,
    /// Seed of the synthetic drive's noise (mixed with the robot id).
    pub seed: u64,
    pub room_width_m: f64,
    pub room_height_m: f64,
    /// Replay: the CARMEN log (`.gz` is decompressed).
    pub file: Option<PathBuf>,
    /// Replay: ranges at or beyond this are "no return" (SICK logs use 81.83 m).
    pub replay_range_max_m: f64,
    /// Physics / sensor step of the drive.
    pub step_hz: f64,
    /// Bus: the simulator's sensor-bus endpoints this agent dials (e.g.
    /// `tcp/sim:7500`); multicast and gossip stay off on that session.
    pub bus_connect: Vec<String>,
    /// Bus: no sensor frame for this long and the robot stops (warned once).
    pub bus_stale_ms: u64,
    /// Bus: the laser's mounting on the robot, `[x_m, y_m, theta_rad]` (the simulator's
    /// laser sits at `[0.1, 0.0, 0.0]`).
    pub bus_robot_from_laser: [f64; 3],
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            kind: DriveKind::Synthetic,
            seed: 1,
            room_width_m: 12.0,
            room_height_m: 9.0,
            file: None,
            replay_range_max_m: 80.0,
            step_hz: 50.0,
            bus_connect: Vec::new(),
            bus_stale_ms: 500,
            bus_robot_from_laser: [0.1, 0.0, 0.0],
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeleopConfig {
    pub max_speed_mps: f64,
    pub max_turn_radps: f64,
    /// A teleop command is obeyed at most this long, whatever its expiry says.
    pub max_horizon_ms: u64,
}

impl Default for TeleopConfig {
    fn default() -> Self {
        Self {
            max_speed_mps: 1.0,
            max_turn_radps: 1.5,
            max_horizon_ms: 1_000,
        }
    }
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            robot_id: 1,
            mission: "sar".to_owned(),
            may_be_master: true,
            receive_peer_scans: false,
            carries_relay: false,
            explore_at_start: true,
            rates: Rates::default(),
            drive: DriveConfig::default(),
            teleop: TeleopConfig::default(),
            ingest_queue: 256,
            mesh: MeshConfig {
                connect: vec!["tcp/127.0.0.1:7447".to_owned()],
                ..MeshConfig::default()
            },
            budget: BudgetConfig::default(),
            store_dir: None,
            store_cache_kib: DEFAULT_STORE_CACHE_KIB,
            autonomy: AutonomyConfig::default(),
            camera: None,
        }
    }
}

/// Default of `store_cache_kib` (replication's default cache bound).
pub const DEFAULT_STORE_CACHE_KIB: u64 = crate::node::replication::DEFAULT_CACHE_BYTES / 1024;
/// Largest `store_cache_kib`: 4 GiB.
pub const MAX_STORE_CACHE_KIB: u64 = 4 * 1024 * 1024;

fn check_rate(key: &str, hz: f64, max: f64) -> Result<(), ConfigError> {
    if hz.is_finite() && (0.0..=max).contains(&hz) {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            key,
            format!("{hz} is outside 0 ..= {max} Hz"),
        ))
    }
}

fn check_positive(key: &str, value: f64, max: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            key,
            format!("{value} is outside (0, {max}]"),
        ))
    }
}

impl AgentConfig {
    /// The region this robot's session uses unless `mesh.region_name` says otherwise.
    pub fn region_name(&self) -> String {
        self.mesh
            .region_name
            .clone()
            .unwrap_or_else(|| robot_region_name(self.robot_id))
    }

    /// Checks every value; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_mission(&self.mission)?;
        if self.budget.bytes_per_s == 0 {
            return Err(ConfigError::invalid(
                "budget.bytes_per_s",
                "must be positive",
            ));
        }
        if self.budget.burst_bytes < 9 * 1024 {
            return Err(ConfigError::invalid(
                "budget.burst_bytes",
                "must hold one sub-map chunk (at least 9216 bytes)",
            ));
        }
        let r = &self.rates;
        check_rate("rates.scan_hz", r.scan_hz, 100.0)?;
        check_rate("rates.odom_hz", r.odom_hz, 200.0)?;
        check_rate("rates.gyro_hz", r.gyro_hz, 200.0)?;
        check_rate("rates.pose_hz", r.pose_hz, 100.0)?;
        check_rate("rates.status_hz", r.status_hz, 10.0)?;
        let d = &self.drive;
        check_positive("drive.room_width_m", d.room_width_m, 1_000.0)?;
        check_positive("drive.room_height_m", d.room_height_m, 1_000.0)?;
        check_positive("drive.replay_range_max_m", d.replay_range_max_m, 1_000.0)?;
        check_positive("drive.step_hz", d.step_hz, 1_000.0)?;
        if d.room_width_m < 3.0 || d.room_height_m < 3.0 {
            return Err(ConfigError::invalid(
                "drive.room_width_m",
                "the synthetic room must be at least 3 m x 3 m",
            ));
        }
        match (d.kind, &d.file) {
            (DriveKind::Replay, None) => {
                return Err(ConfigError::invalid(
                    "drive.file",
                    "drive.kind = \"replay\" needs a file",
                ));
            }
            (DriveKind::Replay, Some(file)) if !file.is_file() => {
                return Err(ConfigError::invalid(
                    "drive.file",
                    format!("{} is not a readable file", file.display()),
                ));
            }
            (DriveKind::Bus, _) if d.bus_connect.is_empty() => {
                return Err(ConfigError::invalid(
                    "drive.bus_connect",
                    "drive.kind = \"bus\" needs at least one endpoint",
                ));
            }
            _ => {}
        }
        if !(1..=60_000).contains(&d.bus_stale_ms) {
            return Err(ConfigError::invalid(
                "drive.bus_stale_ms",
                format!("{} is outside 1 ..= 60000", d.bus_stale_ms),
            ));
        }
        if d.bus_robot_from_laser.iter().any(|v| !v.is_finite()) {
            return Err(ConfigError::invalid(
                "drive.bus_robot_from_laser",
                "must be finite",
            ));
        }
        if let Some(c) = &self.camera {
            c.validate()?;
        }
        let t = &self.teleop;
        check_positive("teleop.max_speed_mps", t.max_speed_mps, 10.0)?;
        check_positive("teleop.max_turn_radps", t.max_turn_radps, 10.0)?;
        if !(1..=10_000).contains(&t.max_horizon_ms) {
            return Err(ConfigError::invalid(
                "teleop.max_horizon_ms",
                format!("{} is outside 1 ..= 10000", t.max_horizon_ms),
            ));
        }
        if self.store_cache_kib > MAX_STORE_CACHE_KIB {
            return Err(ConfigError::invalid(
                "store_cache_kib",
                format!(
                    "{} is outside 0 ..= {MAX_STORE_CACHE_KIB}",
                    self.store_cache_kib
                ),
            ));
        }
        if !(1..=65_536).contains(&self.ingest_queue) {
            return Err(ConfigError::invalid(
                "ingest_queue",
                format!("{} is outside 1 ..= 65536", self.ingest_queue),
            ));
        }
        self.mesh.validate("mesh")
    }
}

/// Command-line flags of `meshslam-agent`. Every flag overrides the file.
#[derive(Debug, Clone, Default, clap::Parser)]
#[command(
    name = "meshslam-agent",
    version,
    about = "meshslam robot agent: one binary for every robot"
)]
pub struct AgentArgs {
    /// TOML config file (keys as printed by --print-config).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// robot_id.
    #[arg(long = "robot-id", value_name = "N")]
    pub robot_id: Option<u16>,
    /// mission.
    #[arg(long)]
    pub mission: Option<String>,
    /// may_be_master.
    #[arg(long, value_name = "BOOL")]
    pub may_be_master: Option<bool>,
    /// carries_relay (the session runs as a router).
    #[arg(long, value_name = "BOOL")]
    pub carries_relay: Option<bool>,
    /// explore_at_start.
    #[arg(long, value_name = "BOOL")]
    pub explore_at_start: Option<bool>,
    /// rates.scan_hz.
    #[arg(long, value_name = "HZ")]
    pub scan_hz: Option<f64>,
    /// rates.odom_hz.
    #[arg(long, value_name = "HZ")]
    pub odom_hz: Option<f64>,
    /// rates.pose_hz.
    #[arg(long, value_name = "HZ")]
    pub pose_hz: Option<f64>,
    /// rates.status_hz.
    #[arg(long, value_name = "HZ")]
    pub status_hz: Option<f64>,
    /// drive.kind (synthetic | replay | bus).
    #[arg(long, value_name = "KIND")]
    pub drive: Option<DriveKindArg>,
    /// drive.file (implies --drive replay).
    #[arg(long, value_name = "FILE")]
    pub replay: Option<PathBuf>,
    /// drive.seed.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    #[command(flatten)]
    pub mesh: MeshArgs,
}

/// `--drive` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DriveKindArg {
    Synthetic,
    Replay,
    Bus,
}

impl AgentArgs {
    /// Builds and validates the effective configuration.
    pub fn load(&self) -> Result<AgentConfig, ConfigError> {
        let mut c: AgentConfig = layers::load_file(self.config.as_deref())?;
        let set = |dst: &mut f64, v: Option<f64>| {
            if let Some(v) = v {
                *dst = v;
            }
        };
        if let Some(v) = self.robot_id {
            c.robot_id = v;
        }
        if let Some(v) = &self.mission {
            c.mission = v.clone();
        }
        if let Some(v) = self.may_be_master {
            c.may_be_master = v;
        }
        if let Some(v) = self.carries_relay {
            c.carries_relay = v;
        }
        if let Some(v) = self.explore_at_start {
            c.explore_at_start = v;
        }
        set(&mut c.rates.scan_hz, self.scan_hz);
        set(&mut c.rates.odom_hz, self.odom_hz);
        set(&mut c.rates.pose_hz, self.pose_hz);
        set(&mut c.rates.status_hz, self.status_hz);
        if let Some(kind) = self.drive {
            c.drive.kind = match kind {
                DriveKindArg::Synthetic => DriveKind::Synthetic,
                DriveKindArg::Replay => DriveKind::Replay,
                DriveKindArg::Bus => DriveKind::Bus,
            };
        }
        if let Some(file) = &self.replay {
            c.drive.kind = DriveKind::Replay;
            c.drive.file = Some(file.clone());
        }
        if let Some(v) = self.seed {
            c.drive.seed = v;
        }
        self.mesh.apply(&mut c.mesh);
        c.validate()?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_toml() {
        let config = AgentConfig::default();
        config.validate().unwrap();
        let text = layers::to_toml(&config).unwrap();
        let back: AgentConfig = layers::parse_str(&text, Path::new("printed.toml")).unwrap();
        assert_eq!(back, config);
    }

    #[test]
    fn a_camera_section_gives_the_locator_its_model_and_bad_values_are_named() {
        let text = "[camera]\nwidth_px = 640\nheight_px = 480\nhfov_deg = 60.0\n\
                    robot_from_camera = [0.15, 0.0, 0.0]\npixel_noise_std_px = 0.5\n";
        let config: AgentConfig = layers::parse_str(text, Path::new("agent.toml")).unwrap();
        config.validate().unwrap();
        let model = config.camera.unwrap().model();
        // 640 px over 60°: f = 320 / tan(30°).
        assert!((model.intrinsics.focal_px - 320.0 / 30f64.to_radians().tan()).abs() < 1e-9);
        assert!((model.robot_from_camera.x_m - 0.15).abs() < 1e-12);
        let text = layers::to_toml(&config).unwrap();
        let back: AgentConfig = layers::parse_str(&text, Path::new("printed.toml")).unwrap();
        assert_eq!(back, config);
        for (field, value) in [
            ("hfov_deg", "180.0"),
            ("width_px", "0"),
            ("pixel_noise_std_px", "-1.0"),
        ] {
            let mut bad = config.clone();
            let c = bad.camera.as_mut().unwrap();
            match field {
                "hfov_deg" => c.hfov_deg = value.parse().unwrap(),
                "width_px" => c.width_px = value.parse().unwrap(),
                _ => c.pixel_noise_std_px = value.parse().unwrap(),
            }
            let err = bad.validate().unwrap_err().to_string();
            assert!(err.contains(&format!("camera.{field}")), "{err}");
        }
    }

    #[test]
    fn unknown_nested_key_is_named() {
        let err = layers::parse_str::<AgentConfig>(
            "robot_id = 2\n[rates]\nscan_hz = 5.0\nscna_hz = 5.0\n",
            Path::new("agent.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("scna_hz") && err.contains("line 4"), "{err}");
    }

    #[test]
    fn wrong_type_is_named() {
        let err = layers::parse_str::<AgentConfig>("robot_id = \"two\"\n", Path::new("a.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("robot_id"), "{err}");
    }

    #[test]
    fn bad_values_name_their_key() {
        let cases: [(&str, AgentArgs); 5] = [
            (
                "rates.scan_hz",
                AgentArgs {
                    scan_hz: Some(-1.0),
                    ..AgentArgs::default()
                },
            ),
            (
                "mission",
                AgentArgs {
                    mission: Some("a/b".into()),
                    ..AgentArgs::default()
                },
            ),
            (
                "mesh.connect[0]",
                AgentArgs {
                    mesh: MeshArgs {
                        connect: vec!["127.0.0.1".into()],
                        ..MeshArgs::default()
                    },
                    ..AgentArgs::default()
                },
            ),
            (
                "drive.file",
                AgentArgs {
                    drive: Some(DriveKindArg::Replay),
                    ..AgentArgs::default()
                },
            ),
            (
                "drive.bus_connect",
                AgentArgs {
                    drive: Some(DriveKindArg::Bus),
                    ..AgentArgs::default()
                },
            ),
        ];
        for (key, args) in cases {
            let err = args.load().unwrap_err().to_string();
            assert!(err.contains(key), "{key}: {err}");
        }
    }

    #[test]
    fn flags_override_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("agent.toml");
        std::fs::write(
            &path,
            "robot_id = 3\n[rates]\nscan_hz = 5.0\n[mesh]\nlease_ms = 4000\n",
        )
        .unwrap();
        let args = AgentArgs {
            config: Some(path),
            robot_id: Some(7),
            mesh: MeshArgs {
                lease_ms: Some(2500),
                no_connect: true,
                ..MeshArgs::default()
            },
            ..AgentArgs::default()
        };
        let c = args.load().unwrap();
        assert_eq!(c.robot_id, 7);
        assert_eq!(c.rates.scan_hz, 5.0);
        assert_eq!(c.mesh.lease_ms, 2500);
        assert!(c.mesh.connect.is_empty());
        assert_eq!(c.region_name(), "robot-7");
    }

    #[test]
    fn example_configs_in_deploy_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/examples");
        for name in ["agent.toml", "agent-carrying-relay.toml"] {
            let c: AgentConfig = layers::load_file(Some(&dir.join(name))).unwrap();
            c.validate().unwrap();
        }
    }
}
