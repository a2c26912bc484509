//! `--record FILE.mcap` and `replay`: a live console records real mesh traffic; the file is
//! read back by the `mcap` crate and by the Python `mcap` package (a standard reader), and
//! replayed into a second console whose state, API and exports show the recorded mission.
//! Corrupt and truncated files are refused with an error naming the file.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use meshslam_console::config::ConsoleConfig;
use meshslam_console::record::{MESSAGE_ENCODING, SCHEMA_ENCODING};
use meshslam_console::{RunOptions, start_replay};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    Envelope, Frame, LaserScan, NodeId, ObjectOfInterest, OoiKind, OoiStatus, PoseEstimate,
    RobotId, decode, encode,
};
use reqwest::StatusCode;
use reqwest::header::COOKIE;

use crate::{PASSWORD, Rig, login_at, publish_robot, within};

fn ooi() -> ObjectOfInterest {
    ObjectOfInterest {
        id: 7,
        robot: RobotId(2),
        x_m: 3.5,
        y_m: -1.25,
        covariance: [0.04, 0.0, 0.09],
        frame: Frame::Global,
        kind: OoiKind::Victim,
        status: OoiStatus::Confirmed,
        confidence: 0.9,
        first_seen_ns: 42,
        note: "under the stairs, \"responsive\"".to_owned(),
    }
}

/// Runs the Python `mcap` reader on `path`; returns {topic: (message count, encoding,
/// schema name)}. `None` (with a note) when python3 or the package is missing outside CI.
fn python_read(path: &Path) -> Option<BTreeMap<String, (u64, String, String)>> {
    let script = r#"
import json, sys
from mcap.reader import make_reader
counts = {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        entry = counts.setdefault(channel.topic, [0, channel.message_encoding, schema.name if schema else ""])
        entry[0] += 1
print(json.dumps(counts))
"#;
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(path)
        .output();
    let missing = match &out {
        Err(err) => Some(format!("python3 cannot run: {err}")),
        Ok(o) if !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("No module named 'mcap'") => {
            Some("the Python mcap package is not installed (scripts/test.sh runs `pip install mcap`)".to_owned())
        }
        Ok(_) => None,
    };
    if let Some(why) = missing {
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("the standard MCAP reader is required under CI: {why}");
        }
        eprintln!("SKIPPED the Python MCAP reader check: {why}");
        return None;
    }
    let out = out.unwrap();
    assert!(
        out.status.success(),
        "the Python mcap reader rejected {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let parsed: BTreeMap<String, (u64, String, String)> =
        serde_json::from_slice(&out.stdout).unwrap();
    Some(parsed)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_is_standard_mcap_and_replays_into_the_console() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mission.mcap");
    let record = path.to_str().unwrap().to_owned();
    let rig = Rig::with("console-rec", |c| c.record = record).await;
    let robots = [
        rig.robot_session(1).await,
        rig.robot_session(2).await,
        rig.robot_session(3).await,
    ];
    let scan = LaserScan::from_ranges_m(-1.5, 0.01, 30.0, &[2.0; 301]).unwrap();
    let ooi_key = keys::ooi(&rig.mission, RobotId(2), 7);
    let bad_key = keys::robot(&rig.mission, RobotId(3), Topic::Pose);
    // Publish until the live console shows the three robots, the scan and the object; the
    // last round's poses are what the replay must end with.
    let last_seq = within("the live console sees the mission", async {
        let mut seq = 0u64;
        loop {
            seq += 1;
            for (i, s) in robots.iter().enumerate() {
                publish_robot(s, &rig.mission, i as u16 + 1, seq).await;
            }
            let me = NodeId::Robot(RobotId(1));
            let bytes = encode(&Envelope::new(me, seq, 5, scan.clone())).unwrap();
            robots[0]
                .put(keys::robot(&rig.mission, RobotId(1), Topic::Scan), bytes)
                .await
                .unwrap();
            let bytes = encode(&Envelope::new(NodeId::Robot(RobotId(2)), seq, 5, ooi())).unwrap();
            robots[1].put(&ooi_key, bytes).await.unwrap();
            // Garbage on a pose key: rejected by the decoder, but recorded as received.
            robots[2]
                .put(&bad_key, vec![0xff, 0x00, 0x13])
                .await
                .unwrap();
            let done = {
                let state = rig.console().state.lock().unwrap();
                let ids = state.robot_ids();
                ids == [1, 2, 3]
                    && ids
                        .iter()
                        .all(|id| state.robot(*id).is_some_and(|r| r.pose.is_some()))
                    && state.robot(1).is_some_and(|r| !r.scan_robot_m.is_empty())
                    && state.oois().count() == 1
                    && state.malformed > 0
            };
            if done && seq >= 5 {
                return seq;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    // Let the last round arrive before stopping (the console then drains its queue).
    let live_final = within("the last poses at the live console", async {
        loop {
            let ys: Vec<f32> = {
                let state = rig.console().state.lock().unwrap();
                [1, 2, 3]
                    .iter()
                    .map(|id| state.robot(*id).unwrap().pose.unwrap()[1])
                    .collect()
            };
            if ys.iter().all(|y| (*y - last_seq as f32 * 0.2).abs() < 1e-4) {
                return ys;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    for s in robots {
        s.close().await.unwrap();
    }
    let mission = rig.mission.clone();
    rig.stop().await;

    // 1. The mcap crate reads it: one channel per key, postcard envelopes that decode.
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let stats = summary.stats.as_ref().expect("statistics");
    let mut per_topic: BTreeMap<String, (u64, String, String)> = BTreeMap::new();
    let mut poses_decoded = 0;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let ch = &message.channel;
        let schema = ch
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        let entry =
            per_topic
                .entry(ch.topic.clone())
                .or_insert((0, ch.message_encoding.clone(), schema));
        entry.0 += 1;
        if ch.topic == keys::robot(&mission, RobotId(1), Topic::Pose) {
            let env = decode::<PoseEstimate>(&message.data).unwrap();
            assert_eq!(env.sender, NodeId::Robot(RobotId(1)));
            poses_decoded += 1;
        }
    }
    assert_eq!(
        per_topic.values().map(|v| v.0).sum::<u64>(),
        stats.message_count
    );
    assert!(
        poses_decoded >= last_seq as usize - 1,
        "{poses_decoded} poses"
    );
    for id in 1..=3u16 {
        for (topic, schema) in [
            (Topic::Status, "meshslam.wire.Status"),
            (Topic::Pose, "meshslam.wire.PoseEstimate"),
        ] {
            let key = keys::robot(&mission, RobotId(id), topic);
            let (n, encoding, name) = per_topic.get(&key).unwrap_or_else(|| panic!("{key}"));
            assert!(*n >= 1, "{key}");
            assert_eq!(encoding, MESSAGE_ENCODING);
            assert_eq!(name, schema);
        }
    }
    assert_eq!(per_topic[&ooi_key].2, "meshslam.wire.ObjectOfInterest");
    let schemas: Vec<&str> = summary
        .schemas
        .values()
        .map(|s| s.encoding.as_str())
        .collect();
    assert!(
        schemas
            .iter()
            .all(|e| *e == SCHEMA_ENCODING || *e == "jsonschema")
    );

    // 2. A standard reader (the Python `mcap` package) reads the same channels and counts.
    if let Some(py) = python_read(&path) {
        assert_eq!(
            py, per_topic,
            "the Python reader and the mcap crate disagree"
        );
        eprintln!(
            "python mcap reader: {} channels, {} messages",
            py.len(),
            stats.message_count
        );
    }

    // 3. Replay it into a console that is not on the mesh, as fast as possible.
    let mut config = ConsoleConfig {
        mission: "console-rec".to_owned(),
        http_listen: "127.0.0.1:0".to_owned(),
        ..ConsoleConfig::default()
    };
    config.auth.password_hash = meshslam_console::auth::hash_password(PASSWORD).unwrap();
    let mut replay = within(
        "replay start",
        start_replay(config.clone(), RunOptions::default(), path.clone(), 0.0),
    )
    .await
    .unwrap();
    within("replay done", replay.replay_done.take().unwrap())
        .await
        .unwrap();
    {
        let state = replay.state.lock().unwrap();
        assert_eq!(state.robot_ids(), [1, 2, 3]);
        let ys: Vec<f32> = [1, 2, 3]
            .iter()
            .map(|id| state.robot(*id).unwrap().pose.unwrap()[1])
            .collect();
        assert_eq!(ys, live_final, "the replay ends where the live mission did");
        assert_eq!(state.master(), Some(1));
        assert!(
            state.malformed > 0,
            "the garbage sample is replayed and rejected too"
        );
        assert!(
            state.robots().all(|r| !r.lost),
            "the end of a replay is not 'all lost'"
        );
    }
    let http = reqwest::Client::new();
    let base = format!("http://{}", replay.http_addr);
    let (cookie, csrf) = login_at(&http, &base).await;
    let session: serde_json::Value = http
        .get(format!("{base}/api/session"))
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(
        session["replay_of"]
            .as_str()
            .unwrap()
            .ends_with("mission.mcap"),
        "{session}"
    );
    // Commands are refused: a replay is not on the mesh.
    let r = http
        .post(format!("{base}/api/robots/1/mission"))
        .header(COOKIE, &cookie)
        .header("X-CSRF-Token", &csrf)
        .json(&serde_json::json!({"command": "estop"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::CONFLICT);

    // Exports of the replayed mission.
    let get = |path: &str| {
        http.get(format!("{base}{path}"))
            .header(COOKIE, &cookie)
            .send()
    };
    let r = http
        .get(format!("{base}/api/export/objects.csv"))
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.status(),
        StatusCode::UNAUTHORIZED,
        "exports need a viewer"
    );
    let r = get("/api/export/objects.csv").await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    assert!(
        r.headers()["content-disposition"]
            .to_str()
            .unwrap()
            .contains("console-rec-objects.csv")
    );
    let csv = r.text().await.unwrap();
    let lines: Vec<&str> = csv.split("\r\n").filter(|l| !l.is_empty()).collect();
    assert_eq!(lines[0], meshslam_console::export::OOI_CSV_HEADER);
    assert_eq!(
        lines[1],
        "2,7,victim,confirmed,3.5,-1.25,0.04,0,0.09,0.9,map,42,\"under the stairs, \"\"responsive\"\"\""
    );
    assert_eq!(lines.len(), 2);
    let geo: serde_json::Value = get("/api/export/objects.geojson")
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(geo["type"], "FeatureCollection");
    let f = &geo["features"][0];
    assert_eq!(f["geometry"]["type"], "Point");
    assert_eq!(
        f["geometry"]["coordinates"],
        serde_json::json!([3.5, -1.25])
    );
    assert_eq!(f["properties"]["frame"], "map");
    assert_eq!(f["properties"]["status"], "confirmed");
    let report: serde_json::Value = get("/api/export/report.json")
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(report["mission"], "console-rec");
    assert_eq!(report["robots"].as_array().unwrap().len(), 3);
    assert_eq!(report["objects"]["confirmed"], 1);
    assert_eq!(report["master"], 1);
    assert!(
        report["replay_of"]
            .as_str()
            .unwrap()
            .ends_with("mission.mcap")
    );
    // Robot 1 drove along y at 0.2 m per round: the report's distance says so.
    let d = report["robots"][0]["distance_m"].as_f64().unwrap();
    assert!(d > 0.0 && d <= last_seq as f64 * 0.2 + 1e-3, "{d}");
    within("replay stop", replay.stop()).await.unwrap();

    // 4. Bad files: an error naming the file, never a panic.
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"this is not an MCAP file at all").unwrap();
    let truncated = dir.path().join("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let missing = dir.path().join("missing.mcap");
    for bad in [&garbage, &truncated, &missing] {
        let err = within(
            "replay of a bad file",
            start_replay(config.clone(), RunOptions::default(), bad.clone(), 0.0),
        )
        .await
        .unwrap_err()
        .to_string();
        assert!(
            err.contains(bad.to_str().unwrap()) && err.starts_with("replaying "),
            "{err}"
        );
        eprintln!("refused: {err}");
    }
}
