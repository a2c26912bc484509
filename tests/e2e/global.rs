//! Issue 4 over real Zenoh: master election from liveliness, the master's global-map
//! summary, and failover when the master leaves.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{AnyMessage, MissionId, NodeId, RobotRole};

use crate::seen::observe_with;

use crate::support::{
    InProcAgent, MISSION, agent_config, client, endpoint, free_port, spawn_relay, tempdir,
    wait_for, wait_listening,
};

#[derive(Debug, Default)]
struct Seen {
    role: BTreeMap<u16, RobotRole>,
    /// Masters of the summaries seen on `map/global`, with when the latest came.
    summaries: BTreeMap<u16, Instant>,
}

/// A relay and two master-eligible agents: robot 1 is master (status role, summary on
/// `map/global`); when it leaves, robot 2 says it is master and publishes its own summary
/// within 3 s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lowest_robot_is_master_and_the_next_takes_over_within_3_s() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let relay_port = free_port();
    let _relay = spawn_relay(1, relay_port, &dir);
    wait_listening(relay_port, Duration::from_secs(10)).await;

    let observer = client(relay_port).await;
    let mission = MissionId::new(MISSION).unwrap();
    let seen: Arc<Mutex<Seen>> = Arc::default();
    let keys = [
        keys::all_robots(&mission, Topic::Status),
        keys::global_map(&mission),
    ];
    let subs = observe_with(&observer, keys, &seen, |s: &mut Seen, h, msg| {
        match (h.sender, msg) {
            (NodeId::Robot(r), AnyMessage::Status(st)) => {
                s.role.insert(r.0, st.role);
            }
            (_, AnyMessage::GlobalMapSummary(g)) => {
                s.summaries.insert(g.master.0, Instant::now());
            }
            _ => {}
        }
    })
    .await;
    let mut c1 = agent_config(1, vec![], vec![endpoint(relay_port)]);
    c1.rates.status_hz = 5.0;
    let mut c2 = agent_config(2, vec![], vec![endpoint(relay_port)]);
    c2.rates.status_hz = 5.0;
    let a1 = InProcAgent::start(c1);
    let a2 = InProcAgent::start(c2);
    a1.wait_ready(Duration::from_secs(10)).await;
    a2.wait_ready(Duration::from_secs(10)).await;
    let s = seen.clone();
    wait_for(
        "robot 1 master, robot 2 follower",
        Duration::from_secs(10),
        || {
            let s = s.lock().unwrap();
            let ok = s.role.get(&1) == Some(&RobotRole::Master)
                && s.role.get(&2) == Some(&RobotRole::Follower)
                && s.summaries.contains_key(&1);
            async move { ok }
        },
    )
    .await;
    let left = Instant::now();
    a1.stop().await;
    let s = seen.clone();
    let took = wait_for("robot 2 takes over", Duration::from_secs(3), || {
        let s = s.lock().unwrap();
        let ok = s.role.get(&2) == Some(&RobotRole::Master)
            && s.summaries.get(&2).is_some_and(|t| *t > left);
        async move { ok }
    })
    .await;
    let summary_after = seen.lock().unwrap().summaries[&2].duration_since(left);
    eprintln!(
        "global e2e: robot 2 master {took:?} after robot 1 left (its latest summary {summary_after:?} after)"
    );
    let stats = a2.stop().await;
    assert_eq!(stats.malformed, 0, "{stats:?}");
    drop(subs);
}
