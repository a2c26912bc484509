//! Console → browser traffic and latency, measured over real sockets:
//! `cargo bench --workspace --bench ui_stream` (add `-- 3 10 20` for other robot counts;
//! each count is measured for 10 s). `--link-kbps K` puts the browser behind the
//! simulator's userspace forwarder limited to K kbit/s (20 ms delay), `--budget B` sets
//! `ui.stream_budget_bytes_per_s` (0: unpaced; default: the console's default).
//!
//! A relay and the console run in-process on 127.0.0.1; N robot sessions publish what a
//! real agent does (scan 10 Hz with 181 beams, pose 10 Hz, status 1 Hz); one SSE client
//! reads `/api/events` as a browser would. Reported: bytes per second to the browser, and
//! the delay from a pose being published to its arrival in the browser's stream.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use meshslam_console::config::ConsoleConfig;
use meshslam_console::{RunOptions, start};
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use meshslam_relay::{RelayConfig, run as run_relay};
use meshslam_sim::impair::{
    Forwarder, ForwarderConfig, Impairment, LinkImpairment, Target, Transport,
};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    Envelope, Frame, LaserScan, MissionId, Mode, NodeId, PoseEstimate, RobotId, RobotRole, Status,
    encode,
};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[derive(Debug, Clone, Copy)]
struct Setup {
    link_kbps: Option<f64>,
    budget: Option<u64>,
}

async fn measure(robots: u16, seconds: u64, setup: Setup) -> (f64, Vec<f64>) {
    let name = format!("bench-ui-{robots}");
    let mission = MissionId::new(&name).unwrap();
    let relay_port = free_port();
    let relay_config = RelayConfig {
        mission: name.clone(),
        mesh: MeshConfig {
            listen: vec![format!("tcp/127.0.0.1:{relay_port}")],
            ..MeshConfig::default()
        },
        ..RelayConfig::default()
    };
    let (relay_stop, relay_stopped) = tokio::sync::oneshot::channel::<()>();
    let relay = tokio::spawn(run_relay(relay_config, async {
        let _ = relay_stopped.await;
    }));
    let mesh = MeshConfig {
        connect: vec![format!("tcp/127.0.0.1:{relay_port}")],
        ..MeshConfig::default()
    };
    let mut console_mesh = mesh.clone();
    // The relay may still be binding: the console retries within its connect timeout.
    console_mesh.connect_timeout_ms = 5_000;
    let config = ConsoleConfig {
        mission: name.clone(),
        http_listen: "127.0.0.1:0".to_owned(),
        mesh: console_mesh,
        auth: meshslam_console::config::AuthConfig {
            read_only_view: true,
            ..Default::default()
        },
        ..ConsoleConfig::default()
    };
    let mut config = config;
    if let Some(budget) = setup.budget {
        config.ui.stream_budget_bytes_per_s = budget;
    }
    let console = start(config, RunOptions::default()).await.unwrap();
    // Optionally through a rate-limited TCP proxy, as a browser on a thin link.
    let forwarder = Forwarder::new(ForwarderConfig::default());
    let http_addr = match setup.link_kbps {
        None => console.http_addr,
        Some(kbps) => {
            let link = forwarder
                .add_link("browser", "console", Transport::Tcp, console.http_addr)
                .await
                .unwrap();
            forwarder
                .apply(
                    &Target::link("browser", "console"),
                    &LinkImpairment {
                        delay_ms: 20.0,
                        rate_kbps: Some(kbps),
                        loss: 0.0,
                        cut: false,
                    },
                )
                .unwrap();
            link.listen_addr
        }
    };
    let url = format!("http://{http_addr}/api/events");

    // Publish times of poses, keyed by (robot, y in mm) — y carries the sequence number.
    let sent: Arc<Mutex<HashMap<(u16, i64), Instant>>> = Arc::default();
    let mut publishers = Vec::new();
    for id in 1..=robots {
        let session = open_session(&mesh, MeshMode::Peer, &format!("robot-{id}"))
            .await
            .unwrap();
        let mission = mission.clone();
        let sent = sent.clone();
        publishers.push(tokio::spawn(async move {
            let me = NodeId::Robot(RobotId(id));
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            let ranges: Vec<f32> = (0..181).map(|i| 2.0 + (i as f32 * 0.05).sin()).collect();
            for seq in 0u64.. {
                tick.tick().await;
                let y_mm = seq as i64 * 10;
                let pose = PoseEstimate {
                    x_m: f32::from(id),
                    y_m: y_mm as f32 / 1000.0,
                    theta_rad: 0.0,
                    covariance: [0.01, 0.0, 0.0, 0.01, 0.0, 0.001],
                    frame: Frame::Local,
                };
                let scan = LaserScan::from_ranges_m(
                    -std::f32::consts::FRAC_PI_2,
                    std::f32::consts::PI / 180.0,
                    30.0,
                    &ranges,
                )
                .unwrap();
                let robot = RobotId(id);
                sent.lock().unwrap().insert((id, y_mm), Instant::now());
                let bytes = encode(&Envelope::new(me, seq, 0, pose)).unwrap();
                session
                    .put(keys::robot(&mission, robot, Topic::Pose), bytes)
                    .await
                    .unwrap();
                let bytes = encode(&Envelope::new(me, seq, 0, scan)).unwrap();
                session
                    .put(keys::robot(&mission, robot, Topic::Scan), bytes)
                    .await
                    .unwrap();
                if seq % 10 == 0 {
                    let status = Status {
                        battery_pct: 80.0,
                        mode: Mode::Exploring,
                        goal_mark: None,
                        role: RobotRole::Follower,
                        carries_relay: false,
                        map: None,
                        link_summary: Vec::new(),
                    };
                    let bytes = encode(&Envelope::new(me, seq, 0, status)).unwrap();
                    session
                        .put(keys::robot(&mission, robot, Topic::Status), bytes)
                        .await
                        .unwrap();
                }
            }
        }));
    }

    // Let subscriptions settle, then read the stream for `seconds`.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let mut response = reqwest::get(&url).await.unwrap();
    let started = Instant::now();
    let mut bytes = 0usize;
    let mut latencies_ms = Vec::new();
    let mut buffer = String::new();
    while started.elapsed() < Duration::from_secs(seconds) {
        let Ok(Ok(Some(chunk))) =
            tokio::time::timeout(Duration::from_secs(2), response.chunk()).await
        else {
            break;
        };
        let arrived = Instant::now();
        bytes += chunk.len();
        buffer.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = buffer.find("\n\n") {
            let event: String = buffer.drain(..end + 2).collect();
            let Some(data) = event.lines().find_map(|l| l.strip_prefix("data: ")) else {
                continue;
            };
            let delta: serde_json::Value = serde_json::from_str(data).unwrap();
            // Whole robot views, and pose-only updates (`poses`: id -> [x, y, θ]).
            let views = delta["robots"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|r| (r["id"].as_u64(), r["pose"][1].as_f64()));
            let poses = delta["poses"]
                .as_object()
                .into_iter()
                .flatten()
                .map(|(id, p)| (id.parse::<u64>().ok(), p[1].as_f64()));
            for (id, y) in views.chain(poses) {
                let (Some(id), Some(y)) = (id, y) else {
                    continue;
                };
                let key = (id as u16, (y * 1000.0).round() as i64);
                if let Some(t) = sent.lock().unwrap().remove(&key) {
                    latencies_ms.push(arrived.duration_since(t).as_secs_f64() * 1e3);
                }
            }
        }
    }
    let rate = bytes as f64 / started.elapsed().as_secs_f64();
    drop(response);
    for p in publishers {
        p.abort();
    }
    console.stop().await.unwrap();
    let _ = relay_stop.send(());
    let _ = relay.await;
    (rate, latencies_ms)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value_of = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .map(|v| {
                v.parse::<f64>()
                    .unwrap_or_else(|_| panic!("{flag} {v}: not a number"))
            })
    };
    let setup = Setup {
        link_kbps: value_of("--link-kbps"),
        budget: value_of("--budget").map(|b| b as u64),
    };
    let counts: Vec<u16> = args
        .iter()
        .enumerate()
        .filter(|(i, _)| *i == 0 || !args[i - 1].starts_with("--"))
        .filter_map(|(_, a)| a.parse().ok())
        .collect();
    let counts = if counts.is_empty() {
        vec![3, 10]
    } else {
        counts
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    println!("{setup:?}");
    println!(
        "| robots | console → browser | pose → browser latency p50 / p95 / max | poses seen |"
    );
    println!("|---|---|---|---|");
    for n in counts {
        let (rate, mut lat) = runtime.block_on(measure(n, 10, setup));
        lat.sort_by(f64::total_cmp);
        println!(
            "| {n} | {:.1} kB/s ({:.0} kbit/s) | {:.0} / {:.0} / {:.0} ms | {} |",
            rate / 1e3,
            rate * 8.0 / 1e3,
            percentile(&lat, 0.5),
            percentile(&lat, 0.95),
            lat.last().copied().unwrap_or(f64::NAN),
            lat.len()
        );
    }
}
