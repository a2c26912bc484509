//! The console's configuration: built-in defaults < TOML file (`--config`) < flags, like the
//! agent and the relay (shared layering in `meshslam_relay::layers`).

use std::net::SocketAddr;
use std::path::PathBuf;

use meshslam_relay::config::{MeshArgs, check_mission};
use meshslam_relay::error::ConfigError;
use meshslam_relay::layers;
use meshslam_relay::mesh::MeshConfig;
use serde::{Deserialize, Serialize};

/// The smallest browser stream budget accepted (one full update of a few robots must fit
/// in a few seconds).
pub const MIN_STREAM_BUDGET_BYTES_PER_S: u64 = 1_000;

/// At this scan (or pose) rate or more the console stays subscribed to every sample.
pub const CONTINUOUS_SCAN_HZ: f64 = 5.0;

/// Effective console configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsoleConfig {
    /// This console's number (several consoles may watch one mission).
    pub console_id: u16,
    /// Mission name: the key-expression namespace shared by every node of one mission.
    pub mission: String,
    /// Where the web UI is served, e.g. `127.0.0.1:8080` (port 0: any free port).
    pub http_listen: String,
    pub auth: AuthConfig,
    pub teleop: ConsoleTeleopConfig,
    pub ui: UiConfig,
    /// Capacity of the bounded queue between Zenoh's callbacks and the state task.
    pub ingest_queue: usize,
    /// Raw laser scans taken from the mesh per second (all robots' scans in one short
    /// subscription window each period), and only while a browser has the live view open
    /// or the Foxglove server is on. 0: never. At [`CONTINUOUS_SCAN_HZ`] or more, or while
    /// recording (`record`), the console stays subscribed and gets every scan. Raw scans
    /// are most of what a thin link to the console carries.
    pub scan_rate_hz: f64,
    /// Robot poses taken from the mesh per second (one per robot per subscription window,
    /// like scans; the robots publish at 10 Hz). At [`CONTINUOUS_SCAN_HZ`] or more, or
    /// while recording, every pose. Ten robots' poses at 10 Hz alone fill a 100 kbit/s link
    /// to the console; at 2 Hz they take a fifth of that.
    pub pose_rate_hz: f64,
    /// Foxglove WebSocket server address, e.g. `127.0.0.1:8765` (port 0: any free port).
    /// Empty (the default): no Foxglove server. It has no login: keep it on a trusted
    /// network.
    pub foxglove_listen: String,
    /// Record the mesh traffic the console receives into this MCAP file (created or
    /// truncated at start, finished at a clean stop). Empty: no recording.
    pub record: String,
    pub mesh: MeshConfig,
}

/// Operator access.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AuthConfig {
    /// The operator's user name.
    pub operator: String,
    /// The operator's password as an Argon2 PHC string (`$argon2id$v=19$...`), made by
    /// `meshslam-console hash-password`. Never the plain password. Empty: nobody can log
    /// in, so nobody can command (the console only watches).
    pub password_hash: String,
    /// Let anyone who reaches the web UI watch (map, robots) without logging in. Commands
    /// always need the login.
    pub read_only_view: bool,
    /// A login session ends after this long without a request.
    pub session_idle_s: u64,
    /// Failed logins from one address within a minute before it is locked out.
    pub max_failed_logins: u32,
    /// How long an address stays locked out.
    pub lockout_s: u64,
}

impl Default for AuthConfig {
    fn default() -> Self {
        Self {
            operator: "operator".to_owned(),
            password_hash: String::new(),
            read_only_view: false,
            session_idle_s: 8 * 3600,
            max_failed_logins: 5,
            lockout_s: 60,
        }
    }
}

/// Commands the console sends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsoleTeleopConfig {
    /// Every teleop command expires this long after it was sent (deadman): the robot stops
    /// when the operator's commands stop arriving.
    pub ttl_ms: u64,
    /// Commands per second one login session may send (token bucket, burst = this).
    pub max_commands_per_s: u32,
    pub max_speed_mps: f64,
    pub max_turn_radps: f64,
}

impl Default for ConsoleTeleopConfig {
    fn default() -> Self {
        Self {
            ttl_ms: 500,
            max_commands_per_s: 20,
            max_speed_mps: 1.0,
            max_turn_radps: 1.5,
        }
    }
}

/// What the browser gets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UiConfig {
    /// Live updates to the browser are batched this often (each carries only what changed).
    pub update_period_ms: u64,
    /// A robot not heard from for this long is shown as lost (and raises an alert).
    pub robot_lost_after_ms: u64,
    /// Trajectory points kept per robot (a point every `trajectory_spacing_m`).
    pub max_trajectory_points: usize,
    pub trajectory_spacing_m: f64,
    /// Beams of the latest scan kept per robot for display.
    pub scan_display_beams: usize,
    /// The site's free floor area, m², for the coverage %; 0: unknown (the UI shows the
    /// mapped area instead).
    pub site_area_m2: f64,
    /// Bytes per second each browser's update stream may use (0: unpaced). Below the
    /// link's rate, so updates never queue on a thin link to the operator's laptop: a
    /// slower stream sends fewer, fuller updates (see `console/src/pacing.rs`). The
    /// default, 8000 B/s (64 kbit/s), leaves a 100 kbit/s link room for commands, page
    /// loads and TCP/IP overhead.
    pub stream_budget_bytes_per_s: u64,
}

impl Default for UiConfig {
    fn default() -> Self {
        Self {
            update_period_ms: 250,
            robot_lost_after_ms: 5_000,
            max_trajectory_points: 5_000,
            trajectory_spacing_m: 0.1,
            scan_display_beams: 90,
            site_area_m2: 0.0,
            stream_budget_bytes_per_s: 8_000,
        }
    }
}

impl Default for ConsoleConfig {
    fn default() -> Self {
        Self {
            console_id: 1,
            mission: "sar".to_owned(),
            http_listen: "127.0.0.1:8080".to_owned(),
            auth: AuthConfig::default(),
            teleop: ConsoleTeleopConfig::default(),
            ui: UiConfig::default(),
            ingest_queue: 1024,
            scan_rate_hz: 1.0,
            pose_rate_hz: 2.0,
            foxglove_listen: String::new(),
            record: String::new(),
            mesh: MeshConfig {
                connect: vec!["tcp/127.0.0.1:7447".to_owned()],
                ..MeshConfig::default()
            },
        }
    }
}

fn check_range<T: PartialOrd + std::fmt::Display + Copy>(
    key: &str,
    value: T,
    min: T,
    max: T,
) -> Result<(), ConfigError> {
    if value >= min && value <= max {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            key,
            format!("{value} is outside {min} ..= {max}"),
        ))
    }
}

impl ConsoleConfig {
    /// The HTTP listen address, parsed.
    pub fn http_addr(&self) -> Result<SocketAddr, ConfigError> {
        self.http_listen.parse().map_err(|err| {
            ConfigError::invalid(
                "http_listen",
                format!("{:?} is not an address:port ({err})", self.http_listen),
            )
        })
    }

    /// The Foxglove server address, parsed (`None`: off).
    pub fn foxglove_addr(&self) -> Result<Option<SocketAddr>, ConfigError> {
        if self.foxglove_listen.is_empty() {
            return Ok(None);
        }
        self.foxglove_listen.parse().map(Some).map_err(|err| {
            ConfigError::invalid(
                "foxglove_listen",
                format!("{:?} is not an address:port ({err})", self.foxglove_listen),
            )
        })
    }

    /// Checks every value; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_mission(&self.mission)?;
        self.http_addr()?;
        self.foxglove_addr()?;
        let a = &self.auth;
        if a.operator.is_empty() || a.operator.len() > 64 {
            return Err(ConfigError::invalid(
                "auth.operator",
                "must be 1 to 64 characters",
            ));
        }
        if !a.password_hash.is_empty() {
            crate::auth::check_password_hash(&a.password_hash)
                .map_err(|why| ConfigError::invalid("auth.password_hash", why))?;
        }
        check_range("auth.session_idle_s", a.session_idle_s, 60, 7 * 24 * 3600)?;
        check_range("auth.max_failed_logins", a.max_failed_logins, 1, 1000)?;
        check_range("auth.lockout_s", a.lockout_s, 1, 24 * 3600)?;
        let t = &self.teleop;
        check_range("teleop.ttl_ms", t.ttl_ms, 50, 5_000)?;
        check_range("teleop.max_commands_per_s", t.max_commands_per_s, 1, 1000)?;
        check_range("teleop.max_speed_mps", t.max_speed_mps, 0.01, 10.0)?;
        check_range("teleop.max_turn_radps", t.max_turn_radps, 0.01, 10.0)?;
        let u = &self.ui;
        check_range("ui.update_period_ms", u.update_period_ms, 20, 10_000)?;
        check_range(
            "ui.robot_lost_after_ms",
            u.robot_lost_after_ms,
            100,
            600_000,
        )?;
        check_range(
            "ui.max_trajectory_points",
            u.max_trajectory_points,
            10,
            1_000_000,
        )?;
        check_range(
            "ui.trajectory_spacing_m",
            u.trajectory_spacing_m,
            0.001,
            100.0,
        )?;
        check_range("ui.scan_display_beams", u.scan_display_beams, 0, 4096)?;
        check_range("ui.site_area_m2", u.site_area_m2, 0.0, 1e9)?;
        if u.stream_budget_bytes_per_s != 0 {
            check_range(
                "ui.stream_budget_bytes_per_s",
                u.stream_budget_bytes_per_s,
                MIN_STREAM_BUDGET_BYTES_PER_S,
                1_000_000_000,
            )?;
        }
        check_range("ingest_queue", self.ingest_queue, 1, 65_536)?;
        check_range("scan_rate_hz", self.scan_rate_hz, 0.0, 1000.0)?;
        check_range("pose_rate_hz", self.pose_rate_hz, 0.1, 1000.0)?;
        self.mesh.validate("mesh")
    }
}

/// `meshslam-console` command line.
#[derive(Debug, Clone, Default, clap::Parser)]
#[command(
    name = "meshslam-console",
    version,
    about = "meshslam remote console: live web UI and teleoperation over the mesh"
)]
pub struct ConsoleArgs {
    #[command(subcommand)]
    pub command: Option<ConsoleCommand>,
    /// TOML config file (keys as printed by --print-config).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// mission.
    #[arg(long)]
    pub mission: Option<String>,
    /// http_listen (address:port of the web UI).
    #[arg(long = "http", value_name = "ADDR:PORT")]
    pub http_listen: Option<String>,
    /// auth.read_only_view.
    #[arg(long, value_name = "BOOL")]
    pub read_only_view: Option<bool>,
    /// foxglove_listen (address:port of the Foxglove WebSocket server; off by default).
    #[arg(long = "foxglove", value_name = "ADDR:PORT")]
    pub foxglove_listen: Option<String>,
    /// record (record the mesh traffic into this MCAP file).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<String>,
    #[command(flatten)]
    pub mesh: MeshArgs,
}

/// Subcommands besides running the console.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ConsoleCommand {
    /// Read a password from standard input and print its Argon2 hash for
    /// `auth.password_hash`.
    HashPassword,
    /// Replay a recording made with `--record` into the console: the web UI (and the
    /// Foxglove server, if configured) show the recorded mission. Not on the mesh: no
    /// robot can be commanded.
    Replay {
        /// The MCAP file.
        #[arg(value_name = "FILE.mcap")]
        file: PathBuf,
        /// Playback speed (1 = as recorded; 0 = everything at once).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
    },
}

impl ConsoleArgs {
    /// Builds and validates the effective configuration.
    pub fn load(&self) -> Result<ConsoleConfig, ConfigError> {
        let mut c: ConsoleConfig = layers::load_file(self.config.as_deref())?;
        if let Some(v) = &self.mission {
            c.mission = v.clone();
        }
        if let Some(v) = &self.http_listen {
            c.http_listen = v.clone();
        }
        if let Some(v) = self.read_only_view {
            c.auth.read_only_view = v;
        }
        if let Some(v) = &self.foxglove_listen {
            c.foxglove_listen = v.clone();
        }
        if let Some(v) = &self.record {
            c.record = v.clone();
        }
        self.mesh.apply(&mut c.mesh);
        c.validate()?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use std::path::Path;

    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_toml() {
        let config = ConsoleConfig::default();
        config.validate().unwrap();
        let text = layers::to_toml(&config).unwrap();
        let back: ConsoleConfig = layers::parse_str(&text, Path::new("printed.toml")).unwrap();
        assert_eq!(back, config);
    }

    #[test]
    fn bad_values_name_their_key() {
        let cases = [
            ("http_listen", "http_listen = \"localhost\"\n"),
            (
                "auth.password_hash",
                "[auth]\npassword_hash = \"hunter2\"\n",
            ),
            ("teleop.ttl_ms", "[teleop]\nttl_ms = 60000\n"),
            ("mission", "mission = \"a b\"\n"),
            ("foxglove_listen", "foxglove_listen = \"8765\"\n"),
        ];
        for (key, text) in cases {
            let c: ConsoleConfig = layers::parse_str(text, Path::new("console.toml")).unwrap();
            let err = c.validate().unwrap_err().to_string();
            assert!(err.contains(key), "{key}: {err}");
        }
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let err = layers::parse_str::<ConsoleConfig>(
            "mission = \"m\"\n[auth]\npasword_hash = \"x\"\n",
            Path::new("console.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("pasword_hash") && err.contains("line 3"),
            "{err}"
        );
    }
}
