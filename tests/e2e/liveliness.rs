//! Test 4: an agent killed with SIGKILL is seen lost within lease + 1 s, and seen again
//! within 2 s of being restarted.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use meshslam_wire::keys;
use meshslam_wire::{MissionId, NodeId, RobotId, Role};
use zenoh::sample::SampleKind;

use crate::support::{
    MISSION, Proc, client, endpoint, free_port, spawn_relay, tempdir, wait_for, wait_listening,
};

const LEASE_MS: u64 = 1_000;

pub fn agent_args(robot: u16, relay_port: u16) -> Vec<String> {
    [
        "--robot-id",
        &robot.to_string(),
        "--mission",
        MISSION,
        "--connect",
        &endpoint(relay_port),
        "--lease-ms",
        &LEASE_MS.to_string(),
    ]
    .map(str::to_owned)
    .to_vec()
}

type Events = Arc<Mutex<Vec<(Instant, NodeId, SampleKind)>>>;

fn last_event(events: &Events, node: NodeId) -> Option<(Instant, SampleKind)> {
    events
        .lock()
        .unwrap()
        .iter()
        .rev()
        .find(|(_, n, _)| *n == node)
        .map(|(t, _, k)| (*t, *k))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_agent_is_lost_then_found_again() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let relay_port = free_port();
    let _relay = spawn_relay(1, relay_port, &dir);
    wait_listening(relay_port, Duration::from_secs(10)).await;

    let observer = client(relay_port).await;
    let mission = MissionId::new(MISSION).unwrap();
    let events: Events = Arc::default();
    let events_cb = events.clone();
    let _sub = observer
        .liveliness()
        .declare_subscriber(keys::alive_role(&mission, Role::Robot))
        .history(true)
        .callback(move |sample| {
            if let Ok((_, node)) = keys::parse_alive(sample.key_expr().as_str()) {
                events_cb
                    .lock()
                    .unwrap()
                    .push((Instant::now(), node, sample.kind()));
            }
        })
        .await
        .unwrap();

    let robot = NodeId::Robot(RobotId(5));
    let mut agent = Proc::spawn(
        "meshslam-agent",
        &agent_args(5, relay_port),
        &dir,
        "agent-5.log",
    );
    wait_for("agent 5 alive", Duration::from_secs(10), || {
        let e = last_event(&events, robot);
        async move { matches!(e, Some((_, SampleKind::Put))) }
    })
    .await;

    let killed_at = Instant::now();
    agent.kill().await;
    let limit = Duration::from_millis(LEASE_MS + 1_000);
    wait_for("agent 5 seen lost", limit, || {
        let e = last_event(&events, robot);
        async move { matches!(e, Some((_, SampleKind::Delete))) }
    })
    .await;
    let lost_after = last_event(&events, robot).unwrap().0 - killed_at;
    eprintln!("test 4: SIGKILL seen as lost after {lost_after:?} (limit {limit:?})");

    let restarted_at = Instant::now();
    let _agent = Proc::spawn(
        "meshslam-agent",
        &agent_args(5, relay_port),
        &dir,
        "agent-5b.log",
    );
    wait_for("agent 5 alive again", Duration::from_secs(2), || {
        let e = last_event(&events, robot);
        async move { matches!(e, Some((_, SampleKind::Put))) }
    })
    .await;
    let back_after = last_event(&events, robot).unwrap().0 - restarted_at;
    eprintln!("test 4: restarted agent seen again after {back_after:?} (limit 2 s)");
}
