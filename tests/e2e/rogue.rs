//! Test 6: a rogue client publishes garbage and oversize payloads on robot keys. Agents
//! count and log them, never crash, and keep publishing.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use meshslam_wire::Frame;
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{Command, Envelope, MissionId, NodeId, PoseEstimate, RobotId, decode, encode};

use crate::liveliness::agent_args;
use crate::support::{
    InProcAgent, MISSION, Proc, agent_config, client, endpoint, free_port, spawn_relay, tempdir,
    wait_for, wait_listening, wait_subscribed,
};

fn fake_pose() -> PoseEstimate {
    PoseEstimate {
        x_m: 1.0,
        y_m: 2.0,
        theta_rad: 0.0,
        covariance: [0.1, 0.0, 0.0, 0.1, 0.0, 0.1],
        frame: Frame::Local,
    }
}

/// Publishes the attack: `rounds` x (garbage on cmd, garbage pose, oversize scan, pose
/// with a forged sender, truncated command). Returns how many malformed messages went out.
async fn attack(session: &zenoh::Session, victim: RobotId, rounds: u32) -> u64 {
    let mission = MissionId::new(MISSION).unwrap();
    let other = RobotId(42);
    let forged = encode(&Envelope::new(NodeId::Robot(RobotId(9)), 0, 0, fake_pose())).unwrap();
    let cmd = encode(&Envelope::new(
        NodeId::Console(1),
        0,
        0,
        Command::Mission(meshslam_wire::MissionCommand::Pause),
    ))
    .unwrap();
    let truncated = cmd[..cmd.len() - 1].to_vec();
    let oversize = vec![0xA5_u8; 200 * 1024];
    let mut sent = 0;
    for i in 0..rounds {
        let garbage: Vec<u8> = (0..64).map(|b| (b * 31 + i * 7) as u8).collect();
        let msgs: [(String, &[u8]); 5] = [
            (keys::robot(&mission, victim, Topic::Cmd), &garbage),
            (keys::robot(&mission, other, Topic::Pose), &garbage),
            (keys::robot(&mission, other, Topic::Scan), &oversize),
            (keys::robot(&mission, other, Topic::Pose), &forged),
            (keys::robot(&mission, victim, Topic::Cmd), &truncated),
        ];
        for (key, payload) in msgs {
            // Block: every rogue message must really arrive, so the counts can be checked.
            session
                .put(key, payload.to_vec())
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .unwrap();
            sent += 1;
        }
    }
    sent
}

/// In-process: the counters add up exactly (malformed + dropped = what was sent).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rogue_messages_are_counted() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let relay_port = free_port();
    let _relay = spawn_relay(1, relay_port, &dir);
    wait_listening(relay_port, Duration::from_secs(10)).await;
    // The attack includes an oversize scan: the victim listens to peers' raw scans.
    let mut config = agent_config(2, vec![], vec![endpoint(relay_port)]);
    config.receive_peer_scans = true;
    let victim = InProcAgent::start(config);
    victim.wait_ready(Duration::from_secs(10)).await;
    let rogue = client(relay_port).await;
    // Attack only once the victim's subscriptions are known on the rogue's side.
    let mission = MissionId::new(MISSION).unwrap();
    for key in [
        keys::robot(&mission, RobotId(2), Topic::Cmd),
        keys::robot(&mission, RobotId(42), Topic::Pose),
        keys::robot(&mission, RobotId(42), Topic::Scan),
    ] {
        wait_subscribed(&rogue, &key, Duration::from_secs(5)).await;
    }
    let published_before = victim.stats.snapshot().published_poses;
    let sent = attack(&rogue, RobotId(2), 20).await;
    let stats = victim.stats.clone();
    wait_for(
        "every rogue message counted",
        Duration::from_secs(5),
        || {
            let s = stats.snapshot();
            async move { s.malformed + s.dropped >= sent }
        },
    )
    .await;
    // Still publishing.
    wait_for("agent keeps publishing", Duration::from_secs(2), || {
        let p = stats.snapshot().published_poses;
        async move { p > published_before + 5 }
    })
    .await;
    let s = victim.stop().await;
    assert_eq!(s.malformed + s.dropped, sent, "{s:?}");
    assert!(s.malformed > 0, "{s:?}");
    assert_eq!(s.commands_applied, 0, "{s:?}");
}

/// Real process: survives, keeps publishing, and logs the count.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rogue_messages_do_not_crash_an_agent_process() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let relay_port = free_port();
    let _relay = spawn_relay(1, relay_port, &dir);
    wait_listening(relay_port, Duration::from_secs(10)).await;
    let mut agent = Proc::spawn(
        "meshslam-agent",
        &agent_args(2, relay_port),
        &dir,
        "agent-2.log",
    );

    let observer = client(relay_port).await;
    let mission = MissionId::new(MISSION).unwrap();
    let poses = Arc::new(AtomicU64::new(0));
    let poses_cb = poses.clone();
    let _sub = observer
        .declare_subscriber(keys::robot(&mission, RobotId(2), Topic::Pose))
        .callback(move |sample| {
            if decode::<PoseEstimate>(&sample.payload().to_bytes()).is_ok() {
                poses_cb.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .unwrap();
    wait_for("agent 2 publishes", Duration::from_secs(10), || {
        let n = poses.load(Ordering::Relaxed);
        async move { n > 0 }
    })
    .await;

    wait_subscribed(
        &observer,
        &keys::robot(&mission, RobotId(2), Topic::Cmd),
        Duration::from_secs(5),
    )
    .await;
    attack(&observer, RobotId(2), 50).await;
    let after_attack = poses.load(Ordering::Relaxed);
    wait_for(
        "agent 2 keeps publishing after the attack",
        Duration::from_secs(3),
        || {
            let n = poses.load(Ordering::Relaxed);
            async move { n > after_attack + 10 }
        },
    )
    .await;
    assert!(
        agent.is_running(),
        "agent process died: {}",
        agent.log_text()
    );
    wait_for(
        "the agent logged the malformed messages",
        Duration::from_secs(3),
        || {
            let log = agent.log_text();
            async move { log.contains("malformed message") && log.contains("malformed_total") }
        },
    )
    .await;
    assert!(
        agent.is_running(),
        "agent process died: {}",
        agent.log_text()
    );
    let log = agent.log_text();
    assert!(!log.contains("panicked"), "{log}");
}
