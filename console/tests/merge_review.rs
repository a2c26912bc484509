//! Merge review over real Zenoh: a robot (the master) publishes its constraint list, the
//! console lists it; reject / restore need the login and the CSRF token and put a
//! `ConstraintDecision` on the mesh. And raw scans: taken from the mesh only while a live
//! view is open.

use std::time::Duration;

use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    ConstraintDecision, ConstraintList, Envelope, LaserScan, MapVersion, NodeId, RobotId, decode,
    encode, samples,
};
use reqwest::StatusCode;
use reqwest::header::COOKIE;
use tokio::sync::mpsc;

use crate::{Rig, publish_robot, within};

pub(crate) fn list(version: u64) -> ConstraintList {
    let mut l = samples::constraint_list();
    l.version = MapVersion {
        version,
        digest: [version as u8; 32],
    };
    l
}

pub(crate) async fn publish_list(
    session: &zenoh::Session,
    rig: &Rig,
    seq: u64,
    l: &ConstraintList,
) {
    let bytes = encode(&Envelope::new(NodeId::Robot(RobotId(1)), seq, 1, l.clone())).unwrap();
    session
        .put(keys::constraint_list(&rig.mission), bytes)
        .await
        .unwrap();
}

/// The `M` messages a robot's `session` hears on `key` (at most 64 queued; the rest and
/// anything that does not decode as an `M` are dropped).
pub(crate) async fn heard<M: meshslam_wire::Message + Send + 'static>(
    session: &zenoh::Session,
    key: String,
) -> (zenoh::pubsub::Subscriber<()>, mpsc::Receiver<Envelope<M>>) {
    let (tx, rx) = mpsc::channel::<Envelope<M>>(64);
    let sub = session
        .declare_subscriber(key)
        .callback(move |sample| {
            if let Ok(env) = decode::<M>(&sample.payload().to_bytes()) {
                let _ = tx.try_send(env);
            }
        })
        .await
        .unwrap();
    (sub, rx)
}

/// The operator decisions a robot (the master) hears on the mesh.
pub(crate) async fn decisions_heard(
    session: &zenoh::Session,
    mission: &meshslam_wire::MissionId,
) -> (
    zenoh::pubsub::Subscriber<()>,
    mpsc::Receiver<Envelope<ConstraintDecision>>,
) {
    heard(session, keys::constraint_decision(mission)).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_constraint_list_is_shown_and_a_reject_needs_the_login_and_reaches_the_mesh() {
    let rig = Rig::new("console-merge").await;
    let master = rig.robot_session(1).await;
    let (_sub, mut rx) = decisions_heard(&master, &rig.mission).await;
    let (cookie, csrf) = rig.login().await;
    let get_list = || async {
        rig.http
            .get(format!("{}/api/constraints", rig.base))
            .header(COOKIE, &cookie)
            .send()
            .await
            .unwrap()
            .json::<serde_json::Value>()
            .await
            .unwrap()
    };
    // The list from the mesh shows up (published until it does, as the master repeats it).
    let v12 = list(12);
    let shown = within("the constraint list at /api/constraints", async {
        let mut seq = 0;
        loop {
            publish_list(&master, &rig, seq, &v12).await;
            seq += 1;
            let l = get_list().await;
            if !l.is_null() {
                return l;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    assert_eq!(shown["version"], 12);
    assert_eq!(shown["master"], 1);
    assert_eq!(shown["total"], 2);
    assert_eq!(shown["digest_hex"], "0c".repeat(32));
    let ids: Vec<&str> = shown["constraints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["1.4-3.17", "2.0-3.2"]);
    assert_eq!(shown["constraints"][0]["status"], "accepted");
    assert_eq!(shown["constraints"][1]["status"], "outlier_consistency");
    assert_eq!(shown["constraints"][0]["a"], serde_json::json!([1, 4]));

    let reject = format!("{}/api/constraints/1.4-3.17/reject", rig.base);
    // No login: 401. Login without the CSRF token: 403. Nothing reaches the mesh.
    let r = rig.http.post(&reject).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let r = rig
        .http
        .post(&reject)
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    // A malformed id is refused.
    let r = rig
        .http
        .post(format!("{}/api/constraints/3.17-1.4/reject", rig.base))
        .header(COOKIE, &cookie)
        .header("X-CSRF-Token", &csrf)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    // With both: a ConstraintDecision from this console arrives at the master.
    let r = rig
        .http
        .post(&reject)
        .header(COOKIE, &cookie)
        .header("X-CSRF-Token", &csrf)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let got = within("the reject at the master", rx.recv()).await.unwrap();
    assert_eq!(got.sender, NodeId::Console(1));
    assert_eq!(got.payload, {
        let mut d = samples::constraint_decision();
        d.reject = true;
        d
    });
    let r = rig
        .http
        .post(format!("{}/api/constraints/1.4-3.17/restore", rig.base))
        .header(COOKIE, &cookie)
        .header("X-CSRF-Token", &csrf)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let got = within("the restore at the master", rx.recv())
        .await
        .unwrap();
    let sample = samples::constraint_decision();
    assert!(!got.payload.reject);
    assert_eq!((got.payload.a, got.payload.b), (sample.a, sample.b));

    // The master's next version lists it as rejected; the console follows.
    let mut v13 = list(13);
    v13.constraints[0].status = meshslam_wire::ConstraintStatus::RejectedByOperator;
    let updated = within("the new list at /api/state", async {
        let mut seq = 100;
        loop {
            publish_list(&master, &rig, seq, &v13).await;
            seq += 1;
            let state: serde_json::Value = rig
                .http
                .get(format!("{}/api/state", rig.base))
                .header(COOKIE, &cookie)
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            if state["constraints"]["version"] == 13 {
                return state;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    assert_eq!(
        updated["constraints"]["constraints"][0]["status"],
        "rejected_by_operator"
    );
    master.close().await.unwrap();
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn raw_scans_are_taken_from_the_mesh_only_while_a_live_view_is_open() {
    let rig = Rig::new("console-scans").await;
    let robot = rig.robot_session(1).await;
    let (cookie, _) = rig.login().await;
    let scan = LaserScan::from_ranges_m(-1.5, 0.01, 30.0, &[2.0; 301]).unwrap();
    let me = NodeId::Robot(RobotId(1));
    let scan_key = keys::robot(&rig.mission, RobotId(1), Topic::Scan);
    let round = |seq: u64| {
        let robot = &robot;
        let scan = scan.clone();
        let scan_key = scan_key.clone();
        let rig = &rig;
        async move {
            // The scan goes first: when the pose after it has arrived, the scan would have.
            let bytes = encode(&Envelope::new(me, seq, 5, scan)).unwrap();
            robot.put(&scan_key, bytes).await.unwrap();
            publish_robot(robot, &rig.mission, 1, seq).await;
        }
    };
    let pose_y = |rig: &Rig| {
        rig.console()
            .state
            .lock()
            .unwrap()
            .robot(1)
            .and_then(|r| r.pose)
            .map(|p| p[1])
    };
    // No live view: twenty rounds of scan + pose arrive as poses only.
    within("twenty poses without a live view", async {
        for seq in 1..=20u64 {
            round(seq).await;
            let want = seq as f32 * 0.2;
            while pose_y(&rig).is_none_or(|y| (y - want).abs() > 1e-4) {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        }
    })
    .await;
    {
        let state = rig.console().state.lock().unwrap();
        assert!(state.robot(1).unwrap().scan_robot_m.is_empty());
    }
    assert_eq!(
        rig.console()
            .counters
            .scan_bytes
            .load(std::sync::atomic::Ordering::Relaxed),
        0
    );
    // A live view opens: scans come (at the default 1 Hz) and reach the browser's stream.
    let mut events = rig
        .http
        .get(format!("{}/api/events", rig.base))
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap();
    assert_eq!(events.status(), StatusCode::OK);
    let mut text = String::new();
    within("a scan in the live view", async {
        let mut seq = 100;
        loop {
            round(seq).await;
            seq += 1;
            if let Ok(Ok(Some(chunk))) =
                tokio::time::timeout(Duration::from_millis(100), events.chunk()).await
            {
                text.push_str(&String::from_utf8_lossy(&chunk));
            }
            if text.contains("\"scans\":{\"1\":[[") {
                return;
            }
        }
    })
    .await;
    assert!(
        rig.console()
            .scans
            .windows
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 1
    );
    drop(events);
    robot.close().await.unwrap();
    rig.stop().await;
}
