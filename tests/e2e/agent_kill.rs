//! Issue 4, test 4: an agent process SIGKILLed and restarted resumes from its on-disk
//! store: it still holds (and lists) every sub-map it had, republishes none of them
//! unasked, and numbers its next sub-map right after the last one (nothing lost, nothing
//! twice).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use meshslam_wire::{AnyMessage, MissionId, NodeId, RobotId, SubmapIndex, keys};

use crate::seen::observe_with;

use crate::support::{
    MISSION, Proc, client, endpoint, free_port, spawn_relay, tempdir, wait_for, wait_listening,
};

#[derive(Debug, Default)]
struct Seen {
    /// Robot 1's latest index: the seqs of its own sub-maps it lists.
    own_listed: BTreeSet<u32>,
    /// Chunks robot 1 sent per sub-map seq (all epochs).
    chunks: BTreeMap<u32, u32>,
}

fn own_seqs(index: &SubmapIndex, robot: RobotId) -> BTreeSet<u32> {
    index
        .held
        .iter()
        .filter(|h| h.robot == robot)
        .flat_map(|h| h.ranges.iter().flat_map(|r| r.first..=r.last))
        .collect()
}

fn stored_entries(store: &Path) -> usize {
    std::fs::read_dir(store.join("objects")).map_or(0, |d| {
        d.filter_map(Result::ok)
            .filter(|e| e.path().extension().is_some_and(|x| x == "smap"))
            .count()
    })
}

fn spawn_agent(config: &Path, dir: &Arc<tempfile::TempDir>, log: &str) -> Proc {
    Proc::spawn(
        "meshslam-agent",
        &["--config".to_owned(), config.to_string_lossy().into_owned()],
        dir,
        log,
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkilled_agent_resumes_from_its_store_nothing_lost_nothing_twice() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let relay_port = free_port();
    let _relay = spawn_relay(1, relay_port, &dir);
    wait_listening(relay_port, Duration::from_secs(10)).await;

    let store = dir.path().join("store-1");
    let config = dir.path().join("agent-1.toml");
    std::fs::write(
        &config,
        format!(
            "robot_id = 1\nmission = \"{MISSION}\"\nstore_dir = \"{}\"\n\n[rates]\nstatus_hz = 5.0\n\n\
             [mesh]\nconnect = [\"{}\"]\nconnect_timeout_ms = 5000\nlease_ms = 1000\n",
            store.display(),
            endpoint(relay_port)
        ),
    )
    .unwrap();

    let observer = client(relay_port).await;
    let mission = MissionId::new(MISSION).unwrap();
    let robot = RobotId(1);
    let seen: Arc<Mutex<Seen>> = Arc::default();
    let keys = [
        keys::submap_index(&mission, robot),
        keys::submaps_of(&mission, robot),
    ];
    let subs = observe_with(&observer, keys, &seen, move |s: &mut Seen, h, msg| {
        if h.sender != NodeId::Robot(robot) {
            return;
        }
        match msg {
            AnyMessage::SubmapIndex(i) => s.own_listed = own_seqs(&i, robot),
            AnyMessage::SubmapChunk(c) => {
                *s.chunks.entry(c.submap.seq).or_default() += 1;
            }
            _ => {}
        }
    })
    .await;

    let mut agent = spawn_agent(&config, &dir, "agent-1-first.log");
    let s = seen.clone();
    let st = store.clone();
    wait_for(
        "robot 1 lists and has stored two sub-maps",
        Duration::from_secs(120),
        || {
            let s = s.lock().unwrap();
            let ok = s.own_listed.len() >= 2 && stored_entries(&st) >= s.own_listed.len();
            async move { ok }
        },
    )
    .await;
    agent.kill().await;
    let (before, chunks_before) = {
        let s = seen.lock().unwrap();
        (s.own_listed.clone(), s.chunks.clone())
    };
    let stored_before = stored_entries(&store);
    assert_eq!(
        before,
        (0..before.len() as u32).collect(),
        "robot 1's sub-maps before the kill have a gap"
    );

    let mut agent = spawn_agent(&config, &dir, "agent-1-second.log");
    let next = before.len() as u32;
    let s = seen.clone();
    let took = wait_for(
        "robot 1, restarted, lists its old sub-maps and a new one right after them",
        Duration::from_secs(120),
        || {
            let s = s.lock().unwrap();
            let ok = s.own_listed.contains(&next) && before.is_subset(&s.own_listed);
            async move { ok }
        },
    )
    .await;
    let (after, chunks_after) = {
        let s = seen.lock().unwrap();
        (s.own_listed.clone(), s.chunks.clone())
    };
    agent.kill().await;
    let log = agent.log_text();
    assert!(
        log.contains("sub-map store opened"),
        "no store restore in the log:\n{log}"
    );
    assert_eq!(
        after,
        (0..after.len() as u32).collect(),
        "robot 1's sub-maps after the restart have a gap or a duplicate seq"
    );
    // Nobody asked for the old sub-maps, so they were not announced again.
    for seq in &before {
        assert_eq!(
            chunks_after.get(seq),
            chunks_before.get(seq),
            "sub-map {seq} was republished after the restart"
        );
    }
    let stored_after = stored_entries(&store);
    eprintln!(
        "agent kill e2e: {} sub-maps before the SIGKILL ({stored_before} stored), {} after the restart \
         ({stored_after} stored); the next one (seq {next}) listed {took:.2?} after the restart; \
         old sub-maps re-announced: 0",
        before.len(),
        after.len()
    );
    assert!(stored_after >= after.len().saturating_sub(1) && stored_after <= after.len());
    drop(subs);
}
