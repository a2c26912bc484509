//! Console tests over real sockets: a relay (Zenoh router) in-process on 127.0.0.1, robots
//! as Zenoh peers publishing real wire messages, the console as a client of the relay, and
//! an HTTP client talking to the console's web server. Every wait has a deadline.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod browser;
mod foxglove;
mod goal_marks;
mod map;
mod merge_review;
mod mesh_view;
mod record;
mod thin_link;

use std::future::Future;
use std::time::Duration;

use meshslam_console::config::ConsoleConfig;
use meshslam_console::{RunOptions, Running, start};
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use meshslam_relay::{RelayConfig, run as run_relay};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    Command, Envelope, Frame, MissionCommand, MissionId, Mode, NodeId, PoseEstimate, RobotId,
    RobotRole, Status, decode, encode,
};
use reqwest::StatusCode;
use reqwest::header::{COOKIE, SET_COOKIE};
use tokio::sync::{mpsc, oneshot};

const PASSWORD: &str = "correct horse battery";
const DEADLINE: Duration = Duration::from_secs(10);

async fn within<T>(what: &str, fut: impl Future<Output = T>) -> T {
    tokio::time::timeout(DEADLINE, fut)
        .await
        .unwrap_or_else(|_| panic!("timed out: {what}"))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn mesh_to(port: u16) -> MeshConfig {
    MeshConfig {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        lease_ms: 2_000,
        ..MeshConfig::default()
    }
}

/// A relay, a console behind it, and the mission name.
struct Rig {
    mission: MissionId,
    relay_port: u16,
    console: Option<Running>,
    relay_stop: Option<oneshot::Sender<()>>,
    relay: tokio::task::JoinHandle<()>,
    http: reqwest::Client,
    base: String,
}

impl Rig {
    async fn new(name: &str) -> Rig {
        Rig::with(name, |_| {}).await
    }

    /// A rig whose console config is adjusted by `tweak` before the console starts.
    async fn with(name: &str, tweak: impl FnOnce(&mut ConsoleConfig)) -> Rig {
        Rig::build(name, tweak, None).await
    }

    /// A rig whose console reaches the relay only through `forwarder` (link
    /// "console"-"relay"; impair it with the forwarder).
    async fn behind(
        name: &str,
        tweak: impl FnOnce(&mut ConsoleConfig),
        forwarder: &meshslam_sim::impair::Forwarder,
    ) -> Rig {
        Rig::build(name, tweak, Some(forwarder)).await
    }

    async fn build(
        name: &str,
        tweak: impl FnOnce(&mut ConsoleConfig),
        forwarder: Option<&meshslam_sim::impair::Forwarder>,
    ) -> Rig {
        let mission = MissionId::new(name).unwrap();
        let relay_port = free_port();
        let relay_config = RelayConfig {
            mission: name.to_owned(),
            mesh: MeshConfig {
                listen: vec![format!("tcp/127.0.0.1:{relay_port}")],
                lease_ms: 2_000,
                ..MeshConfig::default()
            },
            ..RelayConfig::default()
        };
        let (relay_stop, relay_stopped) = oneshot::channel::<()>();
        let relay = tokio::spawn(async move {
            run_relay(relay_config, async {
                let _ = relay_stopped.await;
            })
            .await
            .unwrap();
        });
        let console_port = match forwarder {
            None => relay_port,
            Some(f) => {
                let relay_addr = std::net::SocketAddr::from(([127, 0, 0, 1], relay_port));
                f.add_link(
                    "console",
                    "relay",
                    meshslam_sim::impair::Transport::Tcp,
                    relay_addr,
                )
                .await
                .unwrap()
                .listen_addr
                .port()
            }
        };
        let mut config = ConsoleConfig {
            mission: name.to_owned(),
            http_listen: "127.0.0.1:0".to_owned(),
            mesh: mesh_to(console_port),
            ..ConsoleConfig::default()
        };
        config.auth.password_hash = meshslam_console::auth::hash_password(PASSWORD).unwrap();
        config.ui.update_period_ms = 50;
        // Every pose (the tests publish few); the thin-link test goes back to the default.
        config.pose_rate_hz = 10.0;
        // The relay may still be binding: the console retries within its connect timeout.
        config.mesh.connect_timeout_ms = 5_000;
        tweak(&mut config);
        let console = within("console start", start(config, RunOptions::default()))
            .await
            .unwrap();
        let base = format!("http://{}", console.http_addr);
        Rig {
            mission,
            relay_port,
            console: Some(console),
            relay_stop: Some(relay_stop),
            relay,
            http: reqwest::Client::new(),
            base,
        }
    }

    async fn robot_session(&self, id: u16) -> zenoh::Session {
        within(
            "robot session",
            open_session(
                &mesh_to(self.relay_port),
                MeshMode::Peer,
                &format!("robot-{id}"),
            ),
        )
        .await
        .unwrap()
    }

    /// Logs in; returns (cookie header value, CSRF token).
    async fn login(&self) -> (String, String) {
        login_at(&self.http, &self.base).await
    }

    fn console(&self) -> &Running {
        self.console.as_ref().unwrap()
    }

    async fn stop(mut self) {
        within("console stop", self.console.take().unwrap().stop())
            .await
            .unwrap();
        let _ = self.relay_stop.take().unwrap().send(());
        within("relay stop", &mut self.relay).await.unwrap();
    }
}

/// Logs in to the console at `base`; returns (cookie header value, CSRF token).
async fn login_at(http: &reqwest::Client, base: &str) -> (String, String) {
    {
        let r = http
            .post(format!("{base}/api/login"))
            .json(&serde_json::json!({"operator": "operator", "password": PASSWORD}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK);
        let cookie = r.headers()[SET_COOKIE].to_str().unwrap().to_owned();
        assert!(
            cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
            "{cookie}"
        );
        let cookie = cookie.split(';').next().unwrap().to_owned();
        let body: serde_json::Value = r.json().await.unwrap();
        (cookie, body["csrf_token"].as_str().unwrap().to_owned())
    }
}

/// An exploring robot's status; robot 1 is the master.
fn robot_status(id: u16) -> Status {
    Status {
        battery_pct: 90.0,
        mode: Mode::Exploring,
        goal_mark: None,
        role: if id == 1 {
            RobotRole::Master
        } else {
            RobotRole::Follower
        },
        carries_relay: false,
        map: None,
        link_summary: Vec::new(),
    }
}

/// A 180° laser scan at 1° (as the robots' lasers) with these ranges.
fn half_circle_scan(ranges_m: &[f32]) -> meshslam_wire::LaserScan {
    meshslam_wire::LaserScan::from_ranges_m(
        -std::f32::consts::FRAC_PI_2,
        std::f32::consts::PI / 180.0,
        30.0,
        ranges_m,
    )
    .unwrap()
}

async fn publish_robot(session: &zenoh::Session, mission: &MissionId, id: u16, seq: u64) {
    let me = NodeId::Robot(RobotId(id));
    let status = robot_status(id);
    let pose = PoseEstimate {
        x_m: f32::from(id),
        y_m: seq as f32 * 0.2,
        theta_rad: 0.0,
        covariance: [0.01, 0.0, 0.0, 0.01, 0.0, 0.001],
        frame: Frame::Local,
    };
    let status = encode(&Envelope::new(me, seq, 1, status)).unwrap();
    let pose = encode(&Envelope::new(me, seq, 1, pose)).unwrap();
    let robot = RobotId(id);
    session
        .put(keys::robot(mission, robot, Topic::Status), status)
        .await
        .unwrap();
    session
        .put(keys::robot(mission, robot, Topic::Pose), pose)
        .await
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_robots_appear_in_the_state_and_the_event_stream() {
    let rig = Rig::new("console-see").await;
    let (cookie, _) = rig.login().await;
    let robots = [
        rig.robot_session(1).await,
        rig.robot_session(2).await,
        rig.robot_session(3).await,
    ];
    let seen = within("three robots in /api/state", async {
        let mut seq = 0;
        loop {
            seq += 1;
            for (i, s) in robots.iter().enumerate() {
                publish_robot(s, &rig.mission, i as u16 + 1, seq).await;
            }
            let state: serde_json::Value = rig
                .http
                .get(format!("{}/api/state", rig.base))
                .header(COOKIE, &cookie)
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            let robots = state["robots"].as_array().unwrap().clone();
            if robots.len() == 3 && robots.iter().all(|r| !r["pose"].is_null()) {
                return state;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    assert_eq!(seen["master"], 1);
    let modes: Vec<&str> = seen["robots"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["mode"].as_str().unwrap())
        .collect();
    assert_eq!(modes, ["exploring"; 3]);

    // The event stream starts with a full snapshot of the same robots.
    let mut events = rig
        .http
        .get(format!("{}/api/events", rig.base))
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap();
    assert_eq!(events.status(), StatusCode::OK);
    let first = within("first SSE event", async {
        let mut text = String::new();
        while !text.contains("\n\n") {
            let chunk = events.chunk().await.unwrap().expect("stream ended");
            text.push_str(&String::from_utf8_lossy(&chunk));
        }
        text
    })
    .await;
    assert!(first.starts_with("event: delta\ndata: "), "{first}");
    let data = first
        .lines()
        .find_map(|l| l.strip_prefix("data: "))
        .unwrap();
    let delta: serde_json::Value = serde_json::from_str(data).unwrap();
    assert_eq!(delta["full"], true);
    assert_eq!(delta["robots"].as_array().unwrap().len(), 3);
    assert_eq!(delta["trajectories"]["2"][0], 0);
    drop(events);
    for s in robots {
        s.close().await.unwrap();
    }
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commands_need_a_login_and_the_csrf_token_and_reach_the_robot_with_an_expiry() {
    let rig = Rig::new("console-cmd").await;
    let robot = rig.robot_session(1).await;
    let (tx, mut rx) = mpsc::channel::<Envelope<Command>>(64);
    let _sub = robot
        .declare_subscriber(keys::robot(&rig.mission, RobotId(1), Topic::Cmd))
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            if let Ok(env) = decode::<Command>(&bytes) {
                let _ = tx.try_send(env);
            }
        })
        .await
        .unwrap();
    let teleop = format!("{}/api/robots/1/teleop", rig.base);
    let twist = serde_json::json!({"v_mps": 0.4, "omega_radps": -0.2});

    // No login: 401 for commands and for the state (read-only view is off by default).
    let r = rig.http.post(&teleop).json(&twist).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    for path in ["/api/estop_all", "/api/robots/1/mission"] {
        let r = rig
            .http
            .post(format!("{}{path}", rig.base))
            .json(&serde_json::json!({"command": "estop"}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "{path}");
    }
    let r = rig
        .http
        .get(format!("{}/api/state", rig.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    // A wrong password is refused.
    let r = rig
        .http
        .post(format!("{}/api/login", rig.base))
        .json(&serde_json::json!({"operator": "operator", "password": "guess"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);

    let (cookie, csrf) = rig.login().await;
    // Logged in but without the CSRF token: 403.
    let r = rig
        .http
        .post(&teleop)
        .header(COOKIE, &cookie)
        .json(&twist)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);

    // With both: the robot receives the twist, with the console's 500 ms expiry.
    let got = within("teleop command at the robot", async {
        loop {
            let r = rig
                .http
                .post(&teleop)
                .header(COOKIE, &cookie)
                .header("X-CSRF-Token", &csrf)
                .json(&twist)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), StatusCode::OK);
            if let Ok(Some(env)) = tokio::time::timeout(Duration::from_millis(200), rx.recv()).await
            {
                return env;
            }
        }
    })
    .await;
    assert_eq!(got.sender, NodeId::Console(1));
    match got.payload {
        Command::Teleop {
            v_mps, omega_radps, ..
        } => {
            assert!((v_mps - 0.4).abs() < 1e-6 && (omega_radps + 0.2).abs() < 1e-6);
        }
        other => panic!("expected a teleop command, got {other:?}"),
    }
    assert_eq!(got.payload.ttl_ns(got.stamp_ns), Some(500_000_000));

    // Mission commands and the e-stop go through as well.
    let r = rig
        .http
        .post(format!("{}/api/robots/1/mission", rig.base))
        .header(COOKIE, &cookie)
        .header("X-CSRF-Token", &csrf)
        .json(&serde_json::json!({"command": "estop"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let estop = within("e-stop at the robot", async {
        loop {
            let env = rx.recv().await.unwrap();
            if let Command::Mission(m) = env.payload {
                return m;
            }
        }
    })
    .await;
    assert_eq!(estop, MissionCommand::EStop);
    // A malformed mission command names what is wrong.
    let r = rig
        .http
        .post(format!("{}/api/robots/1/mission", rig.base))
        .header(COOKIE, &cookie)
        .header("X-CSRF-Token", &csrf)
        .json(&serde_json::json!({"command": "dance"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    let body: serde_json::Value = r.json().await.unwrap();
    assert!(body["error"].as_str().unwrap().contains("dance"), "{body}");
    robot.close().await.unwrap();
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn repeated_wrong_passwords_lock_the_address_out() {
    let rig = Rig::new("console-lock").await;
    let login = |password: &'static str| {
        rig.http
            .post(format!("{}/api/login", rig.base))
            .json(&serde_json::json!({"operator": "operator", "password": password}))
            .send()
    };
    for _ in 0..5 {
        assert_eq!(
            login("nope").await.unwrap().status(),
            StatusCode::UNAUTHORIZED
        );
    }
    // Locked out now, even with the right password.
    assert_eq!(
        login(PASSWORD).await.unwrap().status(),
        StatusCode::TOO_MANY_REQUESTS
    );
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ui_is_served_from_the_binary() {
    let rig = Rig::new("console-ui").await;
    for (path, content_type, needle) in [
        ("/", "text/html", "meshslam console"),
        ("/app.js", "text/javascript", "EventSource"),
        ("/style.css", "text/css", "canvas"),
    ] {
        let r = rig
            .http
            .get(format!("{}{path}", rig.base))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{path}");
        let ct = r.headers()["content-type"].to_str().unwrap().to_owned();
        assert!(ct.starts_with(content_type), "{path}: {ct}");
        assert!(r.text().await.unwrap().contains(needle), "{path}");
    }
    let r = rig
        .http
        .get(format!("{}/nope", rig.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    rig.stop().await;
}
