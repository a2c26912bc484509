//! Secure mode (issue 8): mutual TLS on every link and access control by certificate
//! common name, with certificates made by the real `meshslam-relay pki` command.
//!
//! Negative checks never pass vacuously: every "X never arrives" is judged only after a
//! positive control sent *after* X on the same path (same session, same relay, same QoS,
//! so in order) did arrive.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use meshslam_relay::mesh::{MeshMode, open_with_config};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    Command, Envelope, Frame, MissionCommand, MissionId, NodeId, PoseEstimate, RobotId, decode,
    encode,
};
use zenoh::qos::CongestionControl;

use crate::liveliness::agent_args;
use crate::seen::{observe, producers, wait_seen};
use crate::support::{
    InProcAgent, MISSION, Proc, TestPki, agent_config, free_port, secure_mesh, secure_session,
    spawn_secure_relay, spawn_secure_relay_with, tempdir, tls_args, tls_endpoint, wait_for,
    wait_listening, wait_subscribed,
};

const UP: Duration = Duration::from_secs(15);

fn mission() -> MissionId {
    MissionId::new(MISSION).unwrap()
}

fn pose_from(robot: u16, seq: u64) -> Vec<u8> {
    let pose = PoseEstimate {
        x_m: 1.0,
        y_m: 2.0,
        theta_rad: 0.0,
        covariance: [0.1, 0.0, 0.0, 0.1, 0.0, 0.1],
        frame: Frame::Local,
    };
    encode(&Envelope::new(
        NodeId::Robot(RobotId(robot)),
        seq,
        seq + 1,
        pose,
    ))
    .unwrap()
}

fn pause_from(sender: NodeId, seq: u64) -> Vec<u8> {
    encode(&Envelope::new(
        sender,
        seq,
        seq + 1,
        Command::Mission(MissionCommand::Pause),
    ))
    .unwrap()
}

async fn put_blocking(session: &zenoh::Session, key: String, payload: Vec<u8>) {
    session
        .put(key, payload)
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
}

/// Every key seen by a subscriber on the whole mission, and liveliness tokens.
#[derive(Clone, Default)]
struct Seen(Arc<Mutex<Vec<String>>>);

impl Seen {
    fn count(&self, key: &str) -> usize {
        self.0.lock().unwrap().iter().filter(|k| *k == key).count()
    }
    fn keys(&self) -> BTreeSet<String> {
        self.0.lock().unwrap().iter().cloned().collect()
    }
}

async fn watch_everything(
    session: &zenoh::Session,
) -> (
    Seen,
    zenoh::pubsub::Subscriber<()>,
    zenoh::pubsub::Subscriber<()>,
) {
    let seen = Seen::default();
    let s = seen.clone();
    let data = session
        .declare_subscriber(keys::mission_all(&mission()))
        .callback(move |sample| s.0.lock().unwrap().push(sample.key_expr().to_string()))
        .await
        .unwrap();
    let s = seen.clone();
    let alive = session
        .liveliness()
        .declare_subscriber(keys::alive_all(&mission()))
        .callback(move |sample| s.0.lock().unwrap().push(sample.key_expr().to_string()))
        .await
        .unwrap();
    (seen, data, alive)
}

/// A node without a certificate, with a certificate from another CA, or speaking plain
/// TCP cannot open a session with a secure relay; a console certificate from the mission
/// CA can (positive control).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nodes_without_a_valid_certificate_cannot_join() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let pki = TestPki::new(&dir, "mission");
    let rogue_pki = TestPki::new(&dir, "rogue");
    let port = free_port();
    let _relay = spawn_secure_relay(1, port, &dir, &pki.issue("mission", "relay", "1"));
    wait_listening(port, UP).await;

    let ok = secure_session(
        pki.issue("mission", "console", "ops"),
        port,
        MeshMode::Client,
        "c",
    )
    .await
    .expect("a mission certificate joins");
    ok.close().await.unwrap();

    // A robot certificate from another CA, even one trusting the mission CA.
    let mut foreign = rogue_pki.issue("rogue", "robot", "1");
    foreign.ca = pki.issue("mission", "relay", "1").ca;
    let err = secure_session(foreign, port, MeshMode::Peer, "robot-1")
        .await
        .expect_err("a certificate from another CA is refused");
    eprintln!("foreign CA: {err}");

    // TLS without a client certificate (the client trusts the mission CA).
    let mesh = crate::support::secure_mesh(
        pki.issue("mission", "relay", "1"),
        vec![],
        vec![tls_endpoint(port)],
    );
    let ca = mesh.tls.as_ref().unwrap().ca.to_string_lossy().into_owned();
    let plain = meshslam_relay::mesh::MeshConfig {
        tls: None,
        ..mesh.clone()
    };
    let mut config = plain.zenoh_config(MeshMode::Client, "c").unwrap();
    config
        .insert_json5(
            "transport/link/tls",
            &serde_json_like(&[("root_ca_certificate", &ca), ("enable_mtls", "false")]),
        )
        .unwrap();
    let err = open_with_config(&plain, config)
        .await
        .expect_err("no client certificate is refused");
    eprintln!("no certificate: {err}");

    // Plain TCP to the TLS port.
    let tcp = meshslam_relay::mesh::MeshConfig {
        connect: vec![crate::support::endpoint(port)],
        connect_timeout_ms: 3_000,
        ..meshslam_relay::mesh::MeshConfig::default()
    };
    let err = meshslam_relay::mesh::open_session(&tcp, MeshMode::Client, "c")
        .await
        .expect_err("plain TCP is refused");
    eprintln!("plain tcp: {err}");
}

/// `{"k": "v", ...}` with string values quoted unless they are `true`/`false`.
fn serde_json_like(entries: &[(&str, &str)]) -> String {
    let body: Vec<String> = entries
        .iter()
        .map(|(k, v)| {
            if *v == "true" || *v == "false" {
                format!("{k:?}: {v}")
            } else {
                format!("{k:?}: {v:?}")
            }
        })
        .collect();
    format!("{{{}}}", body.join(", "))
}

/// Robot 2's certificate publishes on robot 1's keys, on command keys and robot 1's
/// liveliness token: none of it reaches a subscriber; robot 2's own messages, sent after
/// each forgery, do (the positive control).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_certificate_publishes_only_its_own_keys() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let pki = TestPki::new(&dir, "mission");
    let port = free_port();
    let _relay = spawn_secure_relay(1, port, &dir, &pki.issue("mission", "relay", "1"));
    wait_listening(port, UP).await;

    let observer = secure_session(
        pki.issue("mission", "console", "ops"),
        port,
        MeshMode::Client,
        "c",
    )
    .await
    .unwrap();
    let (seen, _data, _alive) = watch_everything(&observer).await;
    let robot2 = secure_session(
        pki.issue("mission", "robot", "2"),
        port,
        MeshMode::Peer,
        "robot-2",
    )
    .await
    .unwrap();
    let m = mission();
    let own = keys::robot(&m, RobotId(2), Topic::Pose);
    wait_subscribed(&robot2, &own, UP).await;

    let forbidden = [
        keys::robot(&m, RobotId(1), Topic::Pose),
        keys::robot(&m, RobotId(1), Topic::Scan),
        keys::robot(&m, RobotId(1), Topic::Cmd),
        keys::robot(&m, RobotId(2), Topic::Cmd),
        keys::submap(&m, RobotId(1), 0),
        keys::ooi(&m, RobotId(1), 1),
        keys::relay_telemetry(&m, 9),
    ];
    const ROUNDS: usize = 20;
    for round in 0..ROUNDS {
        for key in &forbidden {
            let payload = if key.ends_with("/cmd") {
                pause_from(NodeId::Console(1), round as u64)
            } else {
                pose_from(1, round as u64)
            };
            put_blocking(&robot2, key.clone(), payload).await;
        }
        put_blocking(&robot2, own.clone(), pose_from(2, round as u64)).await;
    }
    // Liveliness: a forged token for robot 1, then robot 2's own.
    let forged_token = robot2
        .liveliness()
        .declare_token(keys::alive(&m, NodeId::Robot(RobotId(1))))
        .await
        .unwrap();
    let own_token = robot2
        .liveliness()
        .declare_token(keys::alive(&m, NodeId::Robot(RobotId(2))))
        .await
        .unwrap();
    let own_alive = keys::alive(&m, NodeId::Robot(RobotId(2)));
    let s = seen.clone();
    wait_for("robot 2's own messages and token arrive", UP, || {
        let ok = s.count(&own) >= ROUNDS && s.count(&own_alive) >= 1;
        async move { ok }
    })
    .await;
    let keys_seen = seen.keys();
    for key in &forbidden {
        assert!(!keys_seen.contains(key), "{key} got through: {keys_seen:?}");
    }
    let forged_alive = keys::alive(&m, NodeId::Robot(RobotId(1)));
    assert!(
        !keys_seen.contains(&forged_alive),
        "forged token got through: {keys_seen:?}"
    );
    drop((forged_token, own_token));
}

/// An agent (robot 1) in secure mode: commands from robot 2's certificate never reach it
/// (robot 2's poses, sent after each command, do); the console's certificate commands it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_console_certificate_commands_a_robot() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let pki = TestPki::new(&dir, "mission");
    let port = free_port();
    let _relay = spawn_secure_relay(1, port, &dir, &pki.issue("mission", "relay", "1"));
    wait_listening(port, UP).await;

    let mut config = agent_config(1, vec![], vec![]);
    config.mesh = secure_mesh(
        pki.issue("mission", "robot", "1"),
        vec![],
        vec![tls_endpoint(port)],
    );
    let agent = InProcAgent::start(config);
    agent.wait_ready(UP).await;

    let m = mission();
    let cmd_key = keys::robot(&m, RobotId(1), Topic::Cmd);
    let robot2 = secure_session(
        pki.issue("mission", "robot", "2"),
        port,
        MeshMode::Peer,
        "robot-2",
    )
    .await
    .unwrap();
    wait_subscribed(&robot2, &keys::robot(&m, RobotId(2), Topic::Pose), UP).await;
    const ROUNDS: u64 = 10;
    for seq in 0..ROUNDS {
        put_blocking(
            &robot2,
            cmd_key.clone(),
            pause_from(NodeId::Console(1), seq),
        )
        .await;
        put_blocking(
            &robot2,
            keys::robot(&m, RobotId(2), Topic::Pose),
            pose_from(2, seq),
        )
        .await;
    }
    let stats = agent.stats.clone();
    wait_for("robot 1 hears robot 2's poses", UP, || {
        let n = stats
            .peer(RobotId(2), Topic::Pose)
            .map_or(0, |p| p.messages);
        async move { n >= ROUNDS }
    })
    .await;
    let s = agent.stats.snapshot();
    assert_eq!(s.commands_applied + s.commands_rejected, 0, "{s:?}");

    let console = secure_session(
        pki.issue("mission", "console", "ops"),
        port,
        MeshMode::Client,
        "c",
    )
    .await
    .unwrap();
    wait_subscribed(&console, &cmd_key, UP).await;
    put_blocking(
        &console,
        cmd_key.clone(),
        pause_from(NodeId::Console(1), 100),
    )
    .await;
    wait_for("the console's command is applied", UP, || {
        let n = stats.snapshot().commands_applied;
        async move { n >= 1 }
    })
    .await;
    let s = agent.stop().await;
    assert_eq!(s.commands_applied, 1, "{s:?}");
    assert_eq!(s.malformed, 0, "{s:?}");
}

/// Issue 2's test 1 in secure mode: a relay process, two in-process agents and one agent
/// process (certificates via `--tls-*` flags), all listening on TLS and dialling the
/// relay; every pose reaches every in-process agent and a console observer.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn relay_and_agents_work_in_secure_mode() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let pki = TestPki::new(&dir, "mission");
    let port = free_port();
    let _relay = spawn_secure_relay(1, port, &dir, &pki.issue("mission", "relay", "1"));
    wait_listening(port, UP).await;

    let observer = secure_session(
        pki.issue("mission", "console", "ops"),
        port,
        MeshMode::Client,
        "c",
    )
    .await
    .unwrap();
    let heard: Arc<Mutex<BTreeSet<u16>>> = Arc::default();
    let heard_cb = heard.clone();
    let _sub = observer
        .declare_subscriber(keys::all_robots(&mission(), Topic::Pose))
        .callback(move |sample| {
            if let Ok(env) = decode::<PoseEstimate>(&sample.payload().to_bytes()) {
                heard_cb.lock().unwrap().insert(env.sender.index());
            }
        })
        .await
        .unwrap();

    let agents: Vec<InProcAgent> = [1_u16, 2]
        .iter()
        .map(|&id| {
            let mut c = agent_config(id, vec![], vec![]);
            c.mesh = secure_mesh(
                pki.issue("mission", "robot", &id.to_string()),
                vec![tls_endpoint(free_port())],
                vec![tls_endpoint(port)],
            );
            InProcAgent::start(c)
        })
        .collect();
    let mut args = agent_args(3, port);
    for a in args.iter_mut() {
        if a.starts_with("tcp/") {
            *a = tls_endpoint(port);
        }
    }
    args.extend(["--listen".to_owned(), tls_endpoint(free_port())]);
    args.extend(tls_args(&pki.issue("mission", "robot", "3")));
    let mut process = Proc::spawn("meshslam-agent", &args, &dir, "agent-3.log");
    for a in &agents {
        a.wait_ready(UP).await;
    }
    let took = wait_for(
        "every pose at both in-process agents and the observer",
        UP,
        || {
            let agents_ok = agents.iter().zip([1_u16, 2]).all(|(a, me)| {
                [1_u16, 2, 3]
                    .iter()
                    .filter(|&&o| o != me)
                    .all(|&o| a.stats.peer(RobotId(o), Topic::Pose).is_some())
            });
            let observer_ok = heard.lock().unwrap().len() == 3;
            async move { agents_ok && observer_ok }
        },
    )
    .await;
    eprintln!("secure topology: all poses everywhere {took:?} after the agents were up");
    // Replication and the global map under the access rules: every robot's sub-maps reach
    // every node and all agree on the master's digest.
    let (seen, _seen_subs) = observe(&observer, &mission()).await;
    let agreed = wait_seen(
        &seen,
        "sub-maps of all three robots everywhere and one global map digest, in secure mode",
        Duration::from_secs(120),
        |s| producers(s).len() == 3 && s.sets_complete() && s.digests_agree(),
    )
    .await;
    {
        let s = seen.lock().unwrap();
        eprintln!(
            "secure replication: {} sub-maps of 3 robots on every node, one digest (v{}), {agreed:?} after the poses",
            s.ever.len(),
            s.summary.map_or(0, |(_, v, _)| v.version)
        );
    }
    assert!(process.is_running(), "agent 3 died: {}", process.log_text());
    for a in agents {
        let s = a.stop().await;
        assert_eq!(s.malformed, 0, "{s:?}");
        assert!(s.published_poses > 0 && s.received > 0, "{s:?}");
    }
}

/// Revocation: the relay's `[mesh.access] revoked` names robot 2, whose certificate is
/// still valid under the mission CA. Robot 2's poses never reach the console and nothing
/// reaches robot 2; robot 1's poses, sent after each of robot 2's on the same relay, do
/// (the positive control).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_certificate_gets_nothing_and_sends_nothing() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let pki = TestPki::new(&dir, "mission");
    let port = free_port();
    let access = dir.path().join("revoked.toml");
    std::fs::write(
        &access,
        "[mesh.access]\nrobots = 2\nrelays = 1\nconsoles = [\"ops\"]\nrevoked = [\"robot-2\"]\n",
    )
    .unwrap();
    let _relay = spawn_secure_relay_with(
        1,
        port,
        &dir,
        &pki.issue("mission", "relay", "1"),
        &["--config".to_owned(), access.to_string_lossy().into_owned()],
    );
    wait_listening(port, UP).await;

    let observer = secure_session(
        pki.issue("mission", "console", "ops"),
        port,
        MeshMode::Client,
        "c",
    )
    .await
    .unwrap();
    let (seen, _data, _alive) = watch_everything(&observer).await;
    let robot1 = secure_session(
        pki.issue("mission", "robot", "1"),
        port,
        MeshMode::Peer,
        "robot-1",
    )
    .await
    .unwrap();
    // The TLS handshake still passes (Zenoh's TLS takes no revocation list): the session
    // opens, and access control then gives it nothing.
    let robot2 = secure_session(
        pki.issue("mission", "robot", "2"),
        port,
        MeshMode::Peer,
        "robot-2",
    )
    .await
    .unwrap();
    let (heard_by_2, _data2, _alive2) = watch_everything(&robot2).await;
    let m = mission();
    let own1 = keys::robot(&m, RobotId(1), Topic::Pose);
    let own2 = keys::robot(&m, RobotId(2), Topic::Pose);
    wait_subscribed(&robot1, &own1, UP).await;
    const ROUNDS: usize = 20;
    for round in 0..ROUNDS {
        put_blocking(&robot2, own2.clone(), pose_from(2, round as u64)).await;
        put_blocking(&robot1, own1.clone(), pose_from(1, round as u64)).await;
    }
    let s = seen.clone();
    wait_for("robot 1's poses arrive at the console", UP, || {
        let ok = s.count(&own1) >= ROUNDS;
        async move { ok }
    })
    .await;
    assert_eq!(seen.count(&own2), 0, "{:?}", seen.keys());
    // Its own puts come back to it locally (same session); nothing else does.
    let from_others: Vec<String> = heard_by_2
        .keys()
        .into_iter()
        .filter(|k| *k != own2)
        .collect();
    assert!(
        from_others.is_empty(),
        "the revoked robot heard {from_others:?}"
    );
}
