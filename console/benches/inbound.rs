//! Mesh → console traffic with real agents: `cargo bench --profile dev --workspace --bench
//! inbound -- [seconds]` (default 20 s a scenario).
//!
//! A relay, three agents (the synthetic drive: real local SLAM, scans 10 Hz, poses 10 Hz,
//! sub-maps, the master's global map) and the console run in-process on 127.0.0.1, each
//! with its own Zenoh session over real sockets. Each scenario starts afresh; after a 5 s
//! warm-up the console's ingest counters (payload bytes of every sample it received, and
//! of raw scans) and the bytes of one SSE stream (a browser's live view) are read for the
//! given time. Scenarios: every scan and pose (`scan_rate_hz`, `pose_rate_hz` at or above
//! the continuous rate: what the console did before sampling), scans sampled but every
//! pose, and the defaults (scans 1 Hz, poses 2 Hz) with and without a browser open.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use meshslam_agent::AgentConfig;
use meshslam_console::config::ConsoleConfig;
use meshslam_console::{RunOptions, start};
use meshslam_relay::mesh::MeshConfig;
use meshslam_relay::{RelayConfig, run as run_relay};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Figures {
    inbound_bps: f64,
    scan_bps: f64,
    browser_bps: f64,
    windows: u64,
}

async fn measure(
    name: &str,
    (scan_rate_hz, pose_rate_hz): (f64, f64),
    browser: bool,
    seconds: u64,
) -> Figures {
    let relay_port = free_port();
    let relay_config = RelayConfig {
        mission: name.to_owned(),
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
        connect_timeout_ms: 5_000,
        ..MeshConfig::default()
    };
    let mut agents = Vec::new();
    for id in 1..=3u16 {
        let config = AgentConfig {
            robot_id: id,
            mission: name.to_owned(),
            mesh: mesh.clone(),
            ..AgentConfig::default()
        };
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(meshslam_agent::run(
            config,
            meshslam_agent::RunOptions::default(),
            async {
                let _ = stopped.await;
            },
        ));
        agents.push((stop, task));
    }
    let config = ConsoleConfig {
        mission: name.to_owned(),
        http_listen: "127.0.0.1:0".to_owned(),
        mesh: mesh.clone(),
        scan_rate_hz,
        pose_rate_hz,
        auth: meshslam_console::config::AuthConfig {
            read_only_view: true,
            ..Default::default()
        },
        ..ConsoleConfig::default()
    };
    let console = start(config, RunOptions::default()).await.unwrap();
    let url = format!("http://{}/api/events", console.http_addr);
    let mut response = if browser {
        Some(reqwest::get(&url).await.unwrap())
    } else {
        None
    };
    // Warm-up: sessions connect, agents start mapping, the browser gets its snapshot.
    let warm_until = Instant::now() + Duration::from_secs(5);
    while Instant::now() < warm_until {
        match &mut response {
            Some(r) => {
                let _ = tokio::time::timeout(Duration::from_millis(200), r.chunk()).await;
            }
            None => tokio::time::sleep(Duration::from_millis(200)).await,
        }
    }
    let c = &console.counters;
    let (in0, scan0) = (
        c.received_bytes.load(Ordering::Relaxed),
        c.scan_bytes.load(Ordering::Relaxed),
    );
    let windows0 = console.scans.windows.load(Ordering::Relaxed);
    let started = Instant::now();
    let mut browser_bytes = 0usize;
    while started.elapsed() < Duration::from_secs(seconds) {
        match &mut response {
            Some(r) => {
                if let Ok(Ok(Some(chunk))) =
                    tokio::time::timeout(Duration::from_millis(500), r.chunk()).await
                {
                    browser_bytes += chunk.len();
                }
            }
            None => tokio::time::sleep(Duration::from_millis(200)).await,
        }
    }
    let elapsed = started.elapsed().as_secs_f64();
    let figures = Figures {
        inbound_bps: (c.received_bytes.load(Ordering::Relaxed) - in0) as f64 / elapsed,
        scan_bps: (c.scan_bytes.load(Ordering::Relaxed) - scan0) as f64 / elapsed,
        browser_bps: browser_bytes as f64 / elapsed,
        windows: console.scans.windows.load(Ordering::Relaxed) - windows0,
    };
    drop(response);
    console.stop().await.unwrap();
    for (stop, task) in agents {
        let _ = stop.send(());
        let _ = tokio::time::timeout(Duration::from_secs(10), task).await;
    }
    let _ = relay_stop.send(());
    let _ = relay.await;
    figures
}

fn kbit(bytes_per_s: f64) -> String {
    format!(
        "{:.1} kB/s ({:.0} kbit/s)",
        bytes_per_s / 1e3,
        bytes_per_s * 8.0 / 1e3
    )
}

fn main() {
    let seconds: u64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(20);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    println!(
        "| scenario (3 agents, {seconds} s) | mesh → console | of which scans | console → browser | scan windows |"
    );
    println!("|---|---|---|---|---|");
    for (i, (label, rates, browser)) in [
        ("every scan and pose (session 3)", (1000.0, 1000.0), true),
        ("scans 1 Hz, every pose (session 4)", (1.0, 1000.0), true),
        (
            "defaults: scans 1 Hz, poses 2 Hz, browser open",
            (1.0, 2.0),
            true,
        ),
        ("defaults, no browser", (1.0, 2.0), false),
    ]
    .into_iter()
    .enumerate()
    {
        let f = runtime.block_on(measure(
            &format!("bench-inbound-{i}"),
            rates,
            browser,
            seconds,
        ));
        println!(
            "| {label} | {} | {} | {} | {} |",
            kbit(f.inbound_bps),
            kbit(f.scan_bps),
            if browser {
                kbit(f.browser_bps)
            } else {
                "–".to_owned()
            },
            f.windows
        );
    }
}
