//! Mesh benchmark (a `harness = false` bench: a plain program that prints its figures).
//!
//! - One-way latency (median, p99) of 181-beam scans at 200 msg/s, and throughput (as fast
//!   as `Block` congestion control lets the publisher go), between two Zenoh sessions
//!   configured exactly as agents are (peer, own region): directly (one dials the other)
//!   and through an in-process relay (both only dial the relay).
//! - The bytes per second one real agent puts on the mesh publishing scans at 10 Hz and
//!   odometry at 20 Hz (other streams off): the encoded envelopes as received, and the
//!   relay's Zenoh transport counter for that robot (framing, keep-alives, declarations).
//!
//! Run (dev profile: the workspace builds every dependency at opt-level 2 even in dev, and
//! the release profile would rebuild all of zenoh):
//!
//! ```text
//! cargo bench --profile dev -p meshslam-tests --bench mesh
//! ```
//!
//! All traffic is on 127.0.0.1, one host clock, so latency = arrival - sender stamp.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use meshslam_agent::{AgentConfig, AgentStats, RunOptions};
use meshslam_relay::RelayConfig;
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    Envelope, LaserScan, MissionId, NodeId, RelayTelemetry, RobotId, decode, encode, peek_header,
};
use tokio::sync::watch;
use zenoh::qos::CongestionControl;

const MISSION: &str = "bench";
const LATENCY_MESSAGES: u64 = 2_000;
const LATENCY_RATE_HZ: f64 = 200.0;
const THROUGHPUT_MESSAGES: u64 = 20_000;
const WIRE_WINDOW: Duration = Duration::from_secs(10);

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

fn free_port() -> anyhow::Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").context("bind 127.0.0.1:0")?;
    Ok(listener.local_addr()?.port())
}

fn ep(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!(e).context("zenoh")
}

/// A session configured like agent `robot`'s.
async fn peer(
    robot: u16,
    listen: Vec<String>,
    connect: Vec<String>,
) -> anyhow::Result<zenoh::Session> {
    let mesh = MeshConfig {
        listen,
        connect,
        ..MeshConfig::default()
    };
    Ok(open_session(&mesh, MeshMode::Peer, &format!("robot-{robot}")).await?)
}

fn scan_payload() -> anyhow::Result<LaserScan> {
    let ranges: Vec<f32> = (0..181).map(|i| 2.0 + (i as f32 * 0.05).sin()).collect();
    Ok(LaserScan::from_ranges_m(
        -std::f32::consts::FRAC_PI_2,
        std::f32::consts::PI / 180.0,
        10.0,
        &ranges,
    )?)
}

/// What one stream of scans measured.
struct Run {
    latencies_ns: Vec<u64>,
    elapsed: Duration,
    message_bytes: usize,
}

/// Sends `count` scans from `tx` to `rx` at `rate_hz` (`None`: as fast as possible, with
/// `Block` so nothing is dropped).
async fn stream(
    tx: &zenoh::Session,
    rx: &zenoh::Session,
    count: u64,
    rate_hz: Option<f64>,
) -> anyhow::Result<Run> {
    let mission = MissionId::new(MISSION)?;
    let key = keys::robot(&mission, RobotId(1), Topic::Scan);
    let latencies: Arc<Mutex<Vec<u64>>> = Arc::default();
    let cb = latencies.clone();
    let sub = rx
        .declare_subscriber(key.clone())
        .callback(move |s| {
            let t = now_ns();
            if let Ok(h) = peek_header(&s.payload().to_bytes())
                && let Ok(mut l) = cb.lock()
            {
                l.push(t.saturating_sub(h.stamp_ns));
            }
        })
        .await
        .map_err(zerr)?;
    let publisher = tx
        .declare_publisher(key)
        .congestion_control(if rate_hz.is_some() {
            CongestionControl::Drop
        } else {
            CongestionControl::Block
        })
        .await
        .map_err(zerr)?;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !publisher.matching_status().await.map_err(zerr)?.matching() {
        anyhow::ensure!(Instant::now() < deadline, "the subscriber never matched");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let payload = scan_payload()?;
    let me = NodeId::Robot(RobotId(1));
    let message_bytes = encode(&Envelope::new(me, 0, now_ns(), payload.clone()))?.len();
    let mut ticker = rate_hz.map(|hz| tokio::time::interval(Duration::from_secs_f64(1.0 / hz)));
    let start = Instant::now();
    for seq in 0..count {
        if let Some(t) = ticker.as_mut() {
            t.tick().await;
        }
        let bytes = encode(&Envelope::new(me, seq, now_ns(), payload.clone()))?;
        publisher.put(bytes).await.map_err(zerr)?;
    }
    let received = || latencies.lock().map_or(0, |l| l.len() as u64);
    let deadline = Instant::now() + Duration::from_secs(10);
    while received() < count && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let elapsed = start.elapsed();
    drop(sub);
    let latencies_ns = latencies.lock().map(|l| l.clone()).unwrap_or_default();
    Ok(Run {
        latencies_ns,
        elapsed,
        message_bytes,
    })
}

/// Nearest-rank quantile in milliseconds.
fn quantile_ms(values: &mut [u64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_unstable();
    let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
    values[rank - 1] as f64 / 1e6
}

async fn bench_pair(label: &str, tx: &zenoh::Session, rx: &zenoh::Session) -> anyhow::Result<()> {
    let mut run = stream(tx, rx, LATENCY_MESSAGES, Some(LATENCY_RATE_HZ)).await?;
    println!(
        "{label}: latency of {}-byte scans at {LATENCY_RATE_HZ} msg/s: median {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} of {LATENCY_MESSAGES} received)",
        run.message_bytes,
        quantile_ms(&mut run.latencies_ns, 0.5),
        quantile_ms(&mut run.latencies_ns, 0.99),
        quantile_ms(&mut run.latencies_ns, 1.0),
        run.latencies_ns.len(),
    );
    let run = stream(tx, rx, THROUGHPUT_MESSAGES, None).await?;
    let secs = run.elapsed.as_secs_f64();
    let got = run.latencies_ns.len() as f64;
    println!(
        "{label}: throughput {:.0} msg/s, {:.2} MB/s of encoded scans ({} of {THROUGHPUT_MESSAGES} received in {secs:.2} s)",
        got / secs,
        got * run.message_bytes as f64 / secs / 1e6,
        run.latencies_ns.len(),
    );
    Ok(())
}

/// The relay's rx counter for its (single) peer neighbour.
fn peer_bytes_in(t: &RelayTelemetry) -> Option<u64> {
    t.neighbours
        .iter()
        .filter(|n| n.whatami == meshslam_wire::WhatAmI::Peer)
        .map(|n| n.bytes_in)
        .max()
}

#[allow(clippy::too_many_lines)]
async fn wire_bytes(relay_port: u16) -> anyhow::Result<()> {
    let mission = MissionId::new(MISSION)?;
    let observer = open_session(
        &MeshConfig {
            connect: vec![ep(relay_port)],
            ..MeshConfig::default()
        },
        MeshMode::Client,
        "observer",
    )
    .await?;
    let telemetry: Arc<Mutex<Vec<(Instant, RelayTelemetry)>>> = Arc::default();
    let t_cb = telemetry.clone();
    let _t = observer
        .declare_subscriber(keys::relay_telemetry(&mission, 1))
        .callback(move |s| {
            if let Ok(env) = decode::<RelayTelemetry>(&s.payload().to_bytes())
                && let Ok(mut t) = t_cb.lock()
            {
                t.push((Instant::now(), env.payload));
            }
        })
        .await
        .map_err(zerr)?;
    let received: Arc<Mutex<(u64, u64)>> = Arc::default();
    let p_cb = received.clone();
    let _p = observer
        .declare_subscriber(keys::robot_all(&mission, RobotId(7)))
        .callback(move |s| {
            if let Ok(mut p) = p_cb.lock() {
                p.0 += 1;
                p.1 += s.payload().len() as u64;
            }
        })
        .await
        .map_err(zerr)?;

    let mut config = AgentConfig {
        robot_id: 7,
        mission: MISSION.to_owned(),
        // Subscribes to poses and status only: no inbound scans to count.
        may_be_master: false,
        ..AgentConfig::default()
    };
    config.rates.scan_hz = 10.0;
    config.rates.odom_hz = 20.0;
    config.rates.gyro_hz = 0.0;
    config.rates.pose_hz = 0.0;
    config.rates.status_hz = 0.0;
    config.mesh = MeshConfig {
        connect: vec![ep(relay_port)],
        ..MeshConfig::default()
    };
    let stats = Arc::new(AgentStats::default());
    let (stop_tx, mut stop_rx) = watch::channel(false);
    let agent = tokio::spawn(meshslam_agent::run(
        config,
        RunOptions {
            stats: stats.clone(),
            ..RunOptions::default()
        },
        async move {
            let _ = stop_rx.wait_for(|s| *s).await;
        },
    ));
    let deadline = Instant::now() + Duration::from_secs(10);
    while received.lock().map_or(0, |p| p.0) == 0 {
        anyhow::ensure!(Instant::now() < deadline, "no message of the agent arrived");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Past start-up (declarations), then a steady window.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let read = || received.lock().map(|p| *p).unwrap_or_default();
    let (m0, b0) = read();
    let window_start = Instant::now();
    tokio::time::sleep(WIRE_WINDOW).await;
    let (m1, b1) = read();
    let window_s = window_start.elapsed().as_secs_f64();
    println!(
        "wire: one robot, scans 10 Hz + odometry 20 Hz: {:.1} msg/s, {:.0} B/s of encoded envelopes",
        (m1 - m0) as f64 / window_s,
        (b1 - b0) as f64 / window_s,
    );
    let samples: Vec<(Instant, u64)> = telemetry
        .lock()
        .map(|t| t.clone())
        .unwrap_or_default()
        .iter()
        .filter(|(at, _)| *at >= window_start)
        .filter_map(|(at, t)| peer_bytes_in(t).map(|b| (*at, b)))
        .collect();
    match (samples.first(), samples.last()) {
        (Some(first), Some(last)) if (last.0 - first.0).as_secs_f64() > 1.0 => {
            let dt = (last.0 - first.0).as_secs_f64();
            println!(
                "wire: the relay's Zenoh rx counter for that robot: {:.0} B/s over {dt:.1} s (Zenoh framing, keep-alives, declarations included)",
                (last.1 - first.1) as f64 / dt
            );
        }
        _ => println!("wire: the relay's telemetry listed no peer neighbour in the window"),
    }
    let _ = stop_tx.send(true);
    let stopped = tokio::time::timeout(Duration::from_secs(10), agent)
        .await
        .context("the agent did not stop within 10 s")??
        .context("the agent failed")?;
    println!(
        "wire: the agent published {} scans and {} odometry messages in all",
        stopped.published_scans, stopped.published_odom
    );
    observer.close().await.map_err(zerr)?;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; there are no options to parse.
    // Direct: robot 2 listens, robot 1 dials it.
    let port = free_port()?;
    let rx = peer(2, vec![ep(port)], vec![]).await?;
    let tx = peer(1, vec![], vec![ep(port)]).await?;
    bench_pair("direct peer -> peer", &tx, &rx).await?;
    tx.close().await.map_err(zerr)?;
    rx.close().await.map_err(zerr)?;

    // Through a relay: both dial it, neither listens, so no direct link can exist.
    let relay_port = free_port()?;
    let (stop_tx, mut stop_rx) = watch::channel(false);
    let relay = tokio::spawn(meshslam_relay::run(
        RelayConfig {
            relay_id: 1,
            mission: MISSION.to_owned(),
            mesh: MeshConfig {
                listen: vec![ep(relay_port)],
                connect_timeout_ms: 0,
                ..MeshConfig::default()
            },
            ..RelayConfig::default()
        },
        async move {
            let _ = stop_rx.wait_for(|s| *s).await;
        },
    ));
    let deadline = Instant::now() + Duration::from_secs(10);
    while tokio::net::TcpStream::connect(("127.0.0.1", relay_port))
        .await
        .is_err()
    {
        anyhow::ensure!(Instant::now() < deadline, "the relay never listened");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let rx = peer(2, vec![], vec![ep(relay_port)]).await?;
    let tx = peer(1, vec![], vec![ep(relay_port)]).await?;
    bench_pair("peer -> relay -> peer", &tx, &rx).await?;
    tx.close().await.map_err(zerr)?;
    rx.close().await.map_err(zerr)?;

    wire_bytes(relay_port).await?;
    let _ = stop_tx.send(true);
    tokio::time::timeout(Duration::from_secs(10), relay)
        .await
        .context("the relay did not stop within 10 s")??
        .context("the relay failed")?;
    Ok(())
}
