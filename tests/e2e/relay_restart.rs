//! Test 5: the relay restarts; traffic between agents resumes within 5 s, agents untouched.

use std::time::{Duration, Instant};

use meshslam_wire::RobotId;
use meshslam_wire::keys::Topic;

use crate::support::{
    InProcAgent, agent_config, endpoint, free_port, spawn_relay, tempdir, wait_for, wait_listening,
};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn traffic_resumes_after_relay_restart() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let relay_port = free_port();
    let mut relay = spawn_relay(1, relay_port, &dir);
    wait_listening(relay_port, Duration::from_secs(10)).await;

    // A and C only reach each other through the relay.
    let a = InProcAgent::start(agent_config(1, vec![], vec![endpoint(relay_port)]));
    let c = InProcAgent::start(agent_config(3, vec![], vec![endpoint(relay_port)]));
    a.wait_ready(Duration::from_secs(10)).await;
    c.wait_ready(Duration::from_secs(10)).await;
    let heard = || {
        c.stats
            .peer(RobotId(1), Topic::Pose)
            .map_or(0, |p| p.messages)
    };
    wait_for(
        "C hears A before the restart",
        Duration::from_secs(5),
        || {
            let n = heard();
            async move { n > 0 }
        },
    )
    .await;

    relay.kill().await;
    // Wait until the link is really gone: C stops hearing A.
    let mut last = heard();
    wait_for("C stops hearing A", Duration::from_secs(5), || {
        let now = heard();
        let quiet = now == last;
        last = now;
        async move {
            tokio::time::sleep(Duration::from_millis(300)).await;
            quiet
        }
    })
    .await;

    let before = heard();
    let restarted_at = Instant::now();
    let _relay = spawn_relay(1, relay_port, &dir);
    wait_for(
        "C hears A again after the relay restart",
        Duration::from_secs(5),
        || {
            let n = heard();
            async move { n > before + 2 }
        },
    )
    .await;
    eprintln!(
        "test 5: traffic resumed {:?} after the relay restarted",
        restarted_at.elapsed()
    );
    let a_stats = a.stop().await;
    let c_stats = c.stop().await;
    assert_eq!(a_stats.malformed + c_stats.malformed, 0);
}
