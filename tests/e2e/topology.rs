//! Tests 1-3: who reaches whom through relays and relay-carrying robots.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{MissionId, PoseEstimate, RobotId, decode};

use meshslam_agent::AgentConfig;

use crate::support::{
    InProcAgent, MISSION, agent_config, client, endpoint, free_port, spawn_relay, tempdir,
    wait_for, wait_listening,
};

/// These tests watch raw scans cross the mesh, so the receiving agents subscribe to them
/// (off by default).
fn scan_config(robot_id: u16, listen: Vec<String>, connect: Vec<String>) -> AgentConfig {
    let mut c = agent_config(robot_id, listen, connect);
    c.receive_peer_scans = true;
    c
}

/// 1. A relay and three agents: every agent's pose reaches every other agent and a
///    listening test client within 2 s (counted from the moment all agents are up).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn relay_and_three_agents_all_hear_every_pose() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let relay_port = free_port();
    let _relay = spawn_relay(1, relay_port, &dir);
    wait_listening(relay_port, Duration::from_secs(10)).await;

    let observer = client(relay_port).await;
    let mission = MissionId::new(MISSION).unwrap();
    let heard: Arc<Mutex<BTreeSet<u16>>> = Arc::default();
    let heard_cb = heard.clone();
    let _sub = observer
        .declare_subscriber(keys::all_robots(&mission, Topic::Pose))
        .callback(move |sample| {
            if let Ok(env) = decode::<PoseEstimate>(&sample.payload().to_bytes()) {
                heard_cb.lock().unwrap().insert(env.sender.index());
            }
        })
        .await
        .unwrap();

    // Every agent listens as well as dialling the relay (a real robot accepts links).
    let ids = [1_u16, 2, 3];
    let agents: Vec<InProcAgent> = ids
        .iter()
        .map(|&id| {
            InProcAgent::start(scan_config(
                id,
                vec![endpoint(free_port())],
                vec![endpoint(relay_port)],
            ))
        })
        .collect();
    for a in &agents {
        a.wait_ready(Duration::from_secs(10)).await;
    }

    let took = wait_for(
        "every pose at every agent and the observer",
        Duration::from_secs(2),
        || {
            let all_agents = agents.iter().zip(ids).all(|(a, me)| {
                ids.iter()
                    .filter(|&&other| other != me)
                    .all(|&other| a.stats.peer(RobotId(other), Topic::Pose).is_some())
            });
            let observer_ok = heard.lock().unwrap().len() == ids.len();
            async move { all_agents && observer_ok }
        },
    )
    .await;
    eprintln!("test 1: all poses everywhere {took:?} after the agents were up");

    // Let traffic flow a little, then check no agent saw garbage from its peers.
    tokio::time::sleep(Duration::from_millis(500)).await;
    for (a, me) in agents.iter().zip(ids) {
        for other in ids.iter().filter(|&&o| o != me) {
            let p = a.stats.peer(RobotId(*other), Topic::Pose).unwrap();
            eprintln!(
                "test 1: robot {me} got {} poses of robot {other}: {} skipped seq, {} not newer (duplicates)",
                p.messages, p.seq_gaps, p.not_newer
            );
        }
    }
    for a in agents {
        let s = a.stop().await;
        assert_eq!(s.malformed, 0, "{s:?}");
        assert!(s.published_poses > 0 && s.received > 0, "{s:?}");
    }
}

/// 2. A — relay — C with no link between A and C (neither listens, both only dial the
///    relay, so no direct link can exist): C receives A's scans.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scans_cross_a_relay() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let relay_port = free_port();
    let _relay = spawn_relay(1, relay_port, &dir);
    wait_listening(relay_port, Duration::from_secs(10)).await;

    let a = InProcAgent::start(scan_config(1, vec![], vec![endpoint(relay_port)]));
    let c = InProcAgent::start(scan_config(3, vec![], vec![endpoint(relay_port)]));
    a.wait_ready(Duration::from_secs(10)).await;
    c.wait_ready(Duration::from_secs(10)).await;
    let took = wait_for("C hears 5 of A's scans", Duration::from_secs(5), || {
        let n = c
            .stats
            .peer(RobotId(1), Topic::Scan)
            .map_or(0, |p| p.messages);
        async move { n >= 5 }
    })
    .await;
    eprintln!("test 2: C had 5 of A's scans {took:?} after both were up");
    let a_stats = a.stop().await;
    let c_stats = c.stop().await;
    assert!(a_stats.published_scans >= 5, "{a_stats:?}");
    assert_eq!(c_stats.malformed, 0, "{c_stats:?}");
}

/// 3. A — B — C where B is an agent carrying a relay (router mode); A and C only dial B.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scans_cross_a_relay_carrying_robot() {
    let _serial = crate::support::SERIAL.lock().await;
    let b_port = free_port();
    let mut b_config = scan_config(2, vec![endpoint(b_port)], vec![]);
    b_config.carries_relay = true;
    let b = InProcAgent::start(b_config);
    b.wait_ready(Duration::from_secs(10)).await;

    let a = InProcAgent::start(scan_config(1, vec![], vec![endpoint(b_port)]));
    let c = InProcAgent::start(scan_config(3, vec![], vec![endpoint(b_port)]));
    a.wait_ready(Duration::from_secs(10)).await;
    c.wait_ready(Duration::from_secs(10)).await;
    let took = wait_for(
        "C hears 5 of A's scans through B",
        Duration::from_secs(5),
        || {
            let n = c
                .stats
                .peer(RobotId(1), Topic::Scan)
                .map_or(0, |p| p.messages);
            async move { n >= 5 }
        },
    )
    .await;
    eprintln!("test 3: C had 5 of A's scans {took:?} after A and C were up");
    // B itself hears both, and A hears C back.
    wait_for("B hears A and C; A hears C", Duration::from_secs(2), || {
        let ok = b.stats.peer(RobotId(1), Topic::Pose).is_some()
            && b.stats.peer(RobotId(3), Topic::Pose).is_some()
            && a.stats.peer(RobotId(3), Topic::Scan).is_some();
        async move { ok }
    })
    .await;
    for agent in [a, b, c] {
        let s = agent.stop().await;
        assert_eq!(s.malformed, 0, "{s:?}");
    }
}
