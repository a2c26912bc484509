//! Issue 4/8 storage faults over real Zenoh: agent 2's store entry for one of its own
//! sub-maps is damaged while it is stopped; on restart it reports and quarantines the
//! entry, and ends holding the same bytes again, fetched from agent 1.

use std::path::Path;
use std::time::Duration;

use meshslam_agent::store::format::{self, EntryKey};

use crate::support::{InProcAgent, agent_config, endpoint, free_port, tempdir, wait_for};

/// Valid entries of a store folder: key and file name stem (the payload hash).
fn entries(store: &Path) -> Vec<(EntryKey, String)> {
    let Ok(dir) = std::fs::read_dir(store.join("objects")) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(".smap") else {
            continue;
        };
        let (Some(hash), Ok(bytes)) = (format::parse_hex(stem), std::fs::read(e.path())) else {
            continue;
        };
        if let Ok((key, _)) = format::decode(&bytes, &hash) {
            out.push((key, stem.to_owned()));
        }
    }
    out.sort();
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_corrupt_own_submap_is_quarantined_and_fetched_back_from_a_peer() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let (store1, store2) = (dir.path().join("store-1"), dir.path().join("store-2"));
    let port = free_port();
    let mut c1 = agent_config(1, vec![endpoint(port)], vec![]);
    c1.store_dir = Some(store1.clone());
    let mut c2 = agent_config(2, vec![], vec![endpoint(port)]);
    c2.store_dir = Some(store2.clone());
    let a1 = InProcAgent::start(c1);
    a1.wait_ready(Duration::from_secs(10)).await;
    let a2 = InProcAgent::start(c2.clone());
    a2.wait_ready(Duration::from_secs(10)).await;

    // Robot 2 finishes a sub-map; both stores hold it (agent 1 got it over the mesh).
    let (s1, s2) = (store1.clone(), store2.clone());
    wait_for(
        "a sub-map of robot 2 in both stores",
        Duration::from_secs(180),
        || {
            let mine: Vec<_> = entries(&s2)
                .into_iter()
                .filter(|(k, _)| k.robot == 2)
                .collect();
            let theirs = entries(&s1);
            let ok = mine.iter().any(|m| theirs.contains(m));
            async move { ok }
        },
    )
    .await;
    let before = a2.stop().await;
    assert_eq!(before.store_quarantined, 0, "{before:?}");
    let theirs = entries(&store1);
    let (key, stem) = entries(&store2)
        .into_iter()
        .find(|e| e.0.robot == 2 && theirs.contains(e))
        .unwrap();

    // A flipped byte in the payload of robot 2's own entry, while it is stopped.
    let file = store2.join("objects").join(format!("{stem}.smap"));
    let mut bytes = std::fs::read(&file).unwrap();
    let at = format::HEADER_LEN + (bytes.len() - format::HEADER_LEN - format::DIGEST_LEN) / 2;
    bytes[at] ^= 0x10;
    std::fs::write(&file, &bytes).unwrap();

    let a2 = InProcAgent::start(c2);
    a2.wait_ready(Duration::from_secs(10)).await;
    // Reported (counted; the WARN names file and reason) and moved aside, bytes kept.
    assert_eq!(a2.stats.snapshot().store_quarantined, 1);
    let quarantined = store2.join("quarantine").join(format!("{stem}.smap"));
    assert_eq!(std::fs::read(&quarantined).unwrap(), bytes);
    // Fetched back from agent 1 and stored again: the same content hash under the same
    // key (robot 2 numbers its new sub-maps after it, so only agent 1 can have sent it).
    let s2 = store2.clone();
    wait_for(
        "robot 2's damaged sub-map stored again",
        Duration::from_secs(60),
        || {
            let back = entries(&s2).contains(&(key, stem.clone()));
            async move { back }
        },
    )
    .await;
    let after = a2.stop().await;
    assert!(after.store_written >= 1, "{after:?}");
    assert_eq!(after.malformed, 0, "{after:?}");
    // A clean reopen: nothing damaged any more.
    let (_, report) = meshslam_agent::store::SubmapStore::open(&store2).unwrap();
    assert!(report.quarantined.is_empty(), "{report:?}");
    a1.stop().await;
}
