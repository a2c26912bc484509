//! Mesh benchmark: one-way latency (median, p99) and throughput between two Zenoh
//! sessions configured exactly as agents are (peer, own region), directly and through an
//! in-process relay; and the bytes on the wire of one agent publishing scans at 10 Hz and
//! odometry at 20 Hz (the relay's Zenoh transport counters, so framing and keep-alives
//! are included).
//!
//! Run: `cargo run -p meshslam-tests --example mesh_bench` (dev profile: dependencies
//! are built at opt-level 2 by the workspace profile). All traffic is on 127.0.0.1.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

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

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or(17_447)
}

fn ep(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

async fn peer(robot: u16, listen: Vec<String>, connect: Vec<String>) -> anyhow::Result<zenoh::Session> {
    let mesh = MeshConfig {
        listen,
        connect,
        ..MeshConfig::default()
    };
    Ok(open_session(&mesh, MeshMode::Peer, &format!("robot-{robot}")).await?)
}

fn scan_payload() -> anyhow::Result<LaserScan> {
    let ranges: Vec<f32> = (0..181).map(|i| 2.0 + (i as f32 * 0.05).sin()).collect();
    Ok(LaserScan::from_ranges_m(-1.5708, 0.017_453, 10.0, &ranges)?)
}

/// Sends `count` scans from `tx` to `rx` at `rate_hz` (0 = as fast as possible, with
/// `Block` so nothing is dropped) and returns (latencies, elapsed, bytes per message).
async fn stream(
    tx: &zenoh::Session,
    rx: &zenoh::Session,
    count: u64,
    rate_hz: f64,
) -> anyhow::Result<(Vec<u64>, Duration, usize)> {
    let mission = MissionId::new(MISSION)?;
    let key = keys::robot(&mission, RobotId(1), Topic::Scan);
    let lat: Arc<Mutex<Vec<u64>>> = Arc::default();
    let lat_cb = lat.clone();
    let _sub = rx
        .declare_subscriber(key.clone())
        .callback(move |s| {
            let t = now_ns();
            if let Ok(h) = peek_header(&s.payload().to_bytes()) {
                if let Ok(mut l) = lat_cb.lock() {
                    l.push(t.saturating_sub(h.stamp_ns));
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let publisher = tx
        .declare_publisher(key)
        .congestion_control(if rate_hz > 0.0 { CongestionControl::Drop } else { CongestionControl::Block })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    // Wait until the subscription is known at the publisher.
    let deadline = Instant::now() + Duration::from_secs(10);
    while !publisher.matching_status().await.map_err(|e| anyhow::anyhow!("{e}"))?.matching() {
        anyhow::ensure!(Instant::now() < deadline, "subscriber never matched");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let payload = scan_payload()?;
    let size = encode(&Envelope::new(NodeId::Robot(RobotId(1)), 0, 0, payload.clone()))?.len();
    let start = Instant::now();
    let mut ticker = (rate_hz > 0.0).then(|| tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz)));
    for seq in 0..count {
        if let Some(t) = ticker.as_mut() {
            t.tick().await;
        }
        let bytes = encode(&Envelope::new(NodeId::Robot(RobotId(1)), seq, now_ns(), payload.clone()))?;
        publisher.put(bytes).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    while lat.lock().map_or(0, |l| l.len() as u64) < count && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let elapsed = start.elapsed();
    let l = lat.lock().map(|l| l.clone()).unwrap_or_default();
    Ok((l, elapsed, size))
}

fn q(v: &mut [u64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_unstable();
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1] as f64 / 1e6
}

async fn bench_pair(label: &str, tx: &zenoh::Session, rx: &zenoh::Session) -> anyhow::Result<()> {
    let (mut lat, _, size) = stream(tx, rx, 2_000, 200.0).await?;
    println!(
        "{label}: latency at 200 msg/s of {size}-byte scans: median {:.3} ms, p99 {:.3} ms ({} of 2000 received)",
        q(&mut lat, 0.5),
        q(&mut lat, 0.99),
        lat.len()
    );
    let n = 20_000;
    let (got, elapsed, size) = stream(tx, rx, n, 0.0).await?;
    let secs = elapsed.as_secs_f64();
    println!(
        "{label}: throughput {:.0} msg/s, {:.2} MB/s of payload ({} of {n} received in {secs:.2} s)",
        got.len() as f64 / secs,
        got.len() as f64 * size as f64 / secs / 1e6,
        got.len()
    );
    Ok(())
}

async fn wire_bytes(relay_port: u16) -> anyhow::Result<()> {
    let mission = MissionId::new(MISSION)?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut config = AgentConfig {
        robot_id: 7,
        mission: MISSION.to_owned(),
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
    let mut rx = stop_rx.clone();
    let agent = tokio::spawn(meshslam_agent::run(
        config,
        RunOptions { stats: stats.clone(), ..RunOptions::default() },
        async move {
            let _ = rx.wait_for(|s| *s).await;
        },
    ));
    // Observe the relay's telemetry and the payload sizes.
    let observer = open_session(
        &MeshConfig { connect: vec![ep(relay_port)], ..MeshConfig::default() },
        MeshMode::Client,
        "observer",
    )
    .await?;
    let telemetry: Arc<Mutex<Vec<(Instant, RelayTelemetry)>>> = Arc::default();
    let t_cb = telemetry.clone();
    let _t = observer
        .declare_subscriber(keys::relay_telemetry(&mission, 1))
        .callback(move |s| {
            if let Ok(env) = decode::<RelayTelemetry>(&s.payload().to_bytes()) {
                if let Ok(mut t) = t_cb.lock() {
                    t.push((Instant::now(), env.payload));
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let payload: Arc<Mutex<(u64, u64)>> = Arc::default();
    let p_cb = payload.clone();
    let _p = observer
        .declare_subscriber(keys::robot_all(&mission, RobotId(7)))
        .callback(move |s| {
            if let Ok(mut p) = p_cb.lock() {
                p.0 += 1;
                p.1 += s.payload().len() as u64;
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !stats.snapshot().ready {
        anyhow::ensure!(Instant::now() < deadline, "agent never became ready");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    let p0 = *payload.lock().map_err(|_| anyhow::anyhow!("poisoned"))?;
    let window = Duration::from_secs(10);
    tokio::time::sleep(window).await;
    let p1 = *payload.lock().map_err(|_| anyhow::anyhow!("poisoned"))?;
    let msgs = p1.0 - p0.0;
    let bytes = p1.1 - p0.1;
    println!(
        "wire: one robot, scans 10 Hz + odometry 20 Hz: {:.1} msg/s, {:.0} payload B/s (envelopes as encoded)",
        msgs as f64 / window.as_secs_f64(),
        bytes as f64 / window.as_secs_f64()
    );
    // Relay transport counters for the agent's transport: the first and last telemetry
    // that list a peer neighbour spanning the window.
    let t = telemetry.lock().map(|t| t.clone()).unwrap_or_default();
    let agent_in = |tel: &RelayTelemetry| {
        tel.neighbours
            .iter()
            .filter(|n| n.whatami == meshslam_wire::WhatAmI::Peer)
            .map(|n| n.bytes_in)
            .max()
    };
    let samples: Vec<(Instant, u64)> = t.iter().filter_map(|(at, tel)| agent_in(tel).map(|b| (*at, b))).collect();
    if let (Some(first), Some(last)) = (samples.first(), samples.last()) {
        let dt = (last.0 - first.0).as_secs_f64();
        if dt > 1.0 {
            println!(
                "wire: relay's Zenoh rx counter for that robot's transport: {:.0} B/s over {dt:.1} s (TCP payload incl. Zenoh framing, keep-alives, declarations)",
                (last.1 - first.1) as f64 / dt
            );
        }
    } else {
        println!("wire: relay telemetry listed no peer neighbour (admin-space stats missing)");
    }
    let _ = stop_tx.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(10), agent).await;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    // Direct: robot 2 listens, robot 1 dials it.
    let p2_port = free_port();
    let rx = peer(2, vec![ep(p2_port)], vec![]).await?;
    let tx = peer(1, vec![], vec![ep(p2_port)]).await?;
    bench_pair("direct peer -> peer", &tx, &rx).await?;
    drop((tx, rx));

    // Through a relay: both dial it, neither listens.
    let relay_port = free_port();
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut r = stop_rx.clone();
    let relay = tokio::spawn(meshslam_relay::run(
        RelayConfig {
            relay_id: 1,
            mission: MISSION.to_owned(),
            mesh: MeshConfig { listen: vec![ep(relay_port)], connect_timeout_ms: 0, ..MeshConfig::default() },
            ..RelayConfig::default()
        },
        async move {
            let _ = r.wait_for(|s| *s).await;
        },
    ));
    tokio::time::sleep(Duration::from_millis(500)).await;
    let rx = peer(2, vec![], vec![ep(relay_port)]).await?;
    let tx = peer(1, vec![], vec![ep(relay_port)]).await?;
    bench_pair("peer -> relay -> peer", &tx, &rx).await?;
    drop((tx, rx));

    wire_bytes(relay_port).await?;
    let _ = stop_tx.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(10), relay).await;
    Ok(())
}
