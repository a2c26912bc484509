//! The mesh view and the merge review in a real browser: three robots report their radio
//! links, the topology graph (`#topology`) draws a split mesh; the master's constraint
//! list shows up, a click on "reject" puts a `ConstraintDecision` on the mesh and the
//! master's next version turns the button into "restore".

use std::time::{Duration, Instant};

use fantoccini::Locator;
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{
    ConstraintStatus, Envelope, Frame, LinkSummary, MissionId, NodeId, PoseEstimate, RobotId,
    Status, encode, samples,
};

use crate::browser::{Browser, keep_reporting, log_in};
use crate::merge_review::{decisions_heard, list, publish_list};
use crate::{Rig, robot_status, within};

fn link(peer: NodeId, rssi_dbm: f32, up: bool) -> LinkSummary {
    LinkSummary {
        peer,
        rssi_dbm,
        loss: if up { 0.02 } else { 1.0 },
        up,
    }
}

/// Robot `id`'s radio links: robot 1 - robot 2 strong, robot 2 - relay 1 weak, both up;
/// robot 3's only link (to robot 2) is down, so it is a part of its own. (A robot that
/// reports no links at all is in no part: the parts come from link reports.)
fn links_of(id: u16) -> Vec<LinkSummary> {
    let robot = |i| NodeId::Robot(RobotId(i));
    match id {
        1 => vec![link(robot(2), -55.0, true)],
        2 => vec![
            link(robot(1), -55.0, true),
            link(NodeId::Relay(1), -88.0, true),
        ],
        _ => vec![link(robot(2), -97.0, false)],
    }
}

async fn publish_status_and_pose(session: &zenoh::Session, mission: &MissionId, id: u16, seq: u64) {
    let me = NodeId::Robot(RobotId(id));
    let status = Status {
        link_summary: links_of(id),
        ..robot_status(id)
    };
    let pose = PoseEstimate {
        x_m: f32::from(id),
        y_m: 0.0,
        theta_rad: 0.0,
        covariance: [0.01, 0.0, 0.0, 0.01, 0.0, 0.001],
        frame: Frame::Local,
    };
    let robot = RobotId(id);
    session
        .put(
            keys::robot(mission, robot, Topic::Status),
            encode(&Envelope::new(me, seq, 1, status)).unwrap(),
        )
        .await
        .unwrap();
    session
        .put(
            keys::robot(mission, robot, Topic::Pose),
            encode(&Envelope::new(me, seq, 1, pose)).unwrap(),
        )
        .await
        .unwrap();
}

/// What `#topology` draws: node -> part, link -> (stroke, dashed), and `#partitions`.
const TOPOLOGY_JS: &str = r#"
const svg = document.getElementById("topology");
const nodes = {}, links = {};
for (const g of svg.querySelectorAll("g.node")) nodes[g.getAttribute("data-node")] = g.getAttribute("data-part");
for (const l of svg.querySelectorAll("line[data-link]")) links[l.getAttribute("data-link")] = [l.getAttribute("stroke"), l.hasAttribute("stroke-dasharray")];
return { nodes, links, partitions: document.getElementById("partitions").textContent };
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_topology_graph_shows_a_split_mesh_and_a_reject_click_reaches_the_master() {
    let Some(browser) = Browser::find() else {
        return;
    };
    let rig = Rig::new("console-mesh-view").await;
    let robots = [
        rig.robot_session(1).await,
        rig.robot_session(2).await,
        rig.robot_session(3).await,
    ];
    let (_sub, mut decisions) = decisions_heard(&robots[0], &rig.mission).await;
    let publisher = keep_reporting(&robots, &rig.mission, |s, m, id, seq| async move {
        publish_status_and_pose(&s, &m, id, seq).await;
    });

    let (client, driver) = browser.open().await;
    client.goto(&rig.base).await.unwrap();
    let started = Instant::now();
    log_in(&client).await;

    // The graph: robots 1-3 and relay 1, split in two (robot 3 apart), robot 1 - robot 2.
    let picture = within("the split mesh in #topology", async {
        loop {
            let p = client.execute(TOPOLOGY_JS, vec![]).await.unwrap();
            let nodes = &p["nodes"];
            let drawn = ["robot-1", "robot-2", "robot-3", "relay-1"]
                .iter()
                .all(|n| nodes[n].is_string());
            if drawn
                && p["partitions"]
                    .as_str()
                    .unwrap()
                    .contains("MESH SPLIT into 2 parts")
                && nodes["robot-3"] != nodes["robot-1"]
                && p["links"]["robot-1|robot-2"].is_array()
            {
                return p;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    eprintln!(
        "mesh view: login to the split mesh drawn in {:?}: {picture}",
        started.elapsed()
    );
    let nodes = &picture["nodes"];
    assert_eq!(nodes["robot-1"], nodes["robot-2"], "{picture}");
    assert_eq!(nodes["robot-1"], nodes["relay-1"], "{picture}");
    assert_ne!(nodes["robot-3"], "none", "{picture}");
    // This console is drawn too; no robot reports a link to it, so it is in no part.
    assert_eq!(nodes["console-1"], "none", "{picture}");
    let links = &picture["links"];
    // The map's RSSI colours: strong green, weak red; the down link dashed.
    assert_eq!(links["robot-1|robot-2"], serde_json::json!(["#3c3", false]));
    assert_eq!(links["robot-2|relay-1"], serde_json::json!(["#d33", false]));
    assert_eq!(links["robot-2|robot-3"], serde_json::json!(["#d33", true]));
    let topology_png = client
        .find(Locator::Css("#topology"))
        .await
        .unwrap()
        .screenshot()
        .await
        .unwrap();

    // The master's constraint list in the merge review (published until it shows, as the
    // master repeats it).
    let v12 = list(12);
    within("the constraint rows in #constraints", async {
        let mut seq = 0;
        loop {
            publish_list(&robots[0], &rig, seq, &v12).await;
            seq += 1;
            let rows = client
                .find_all(Locator::Css("#constraints tbody tr"))
                .await
                .unwrap();
            if rows.len() == 2 {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    let reject = client
        .wait()
        .at_most(Duration::from_secs(5))
        .for_element(Locator::Css(
            "#constraints tbody tr:first-child button[data-decide=\"reject\"]:not([disabled])",
        ))
        .await
        .unwrap();
    assert_eq!(
        reject.attr("data-id").await.unwrap().as_deref(),
        Some("1.4-3.17")
    );
    let clicked = Instant::now();
    reject.click().await.unwrap();
    let got = within(
        "the reject from the browser at the master",
        decisions.recv(),
    )
    .await
    .unwrap();
    eprintln!(
        "mesh view: reject click to the decision on the mesh in {:?}",
        clicked.elapsed()
    );
    assert_eq!(got.sender, NodeId::Console(1));
    assert_eq!(got.payload, {
        let mut d = samples::constraint_decision();
        d.reject = true;
        d
    });

    // The master's next version lists it as rejected: the row offers "restore".
    let mut v13 = list(13);
    v13.constraints[0].status = ConstraintStatus::RejectedByOperator;
    within("the restore button", async {
        let mut seq = 100;
        loop {
            publish_list(&robots[0], &rig, seq, &v13).await;
            seq += 1;
            let button = client
                .execute(
                    r##"const b = document.querySelector("#constraints tbody tr:first-child button[data-decide]");
                    return b ? [b.textContent, b.getAttribute("data-decide"), b.getAttribute("data-id")] : null;"##,
                    vec![],
                )
                .await
                .unwrap();
            if button[0] == "restore" {
                assert_eq!(
                    button,
                    serde_json::json!(["restore", "restore", "1.4-3.17"])
                );
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    let status = client
        .find(Locator::Css("#command-status"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(status.contains("1.4-3.17: reject sent"), "{status}");

    let png = client.screenshot().await.unwrap();
    assert!(png.starts_with(b"\x89PNG"), "a PNG screenshot");
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
    std::fs::write(dir.join("console-mesh-view.png"), &png).unwrap();
    std::fs::write(dir.join("console-mesh-view-topology.png"), &topology_png).unwrap();
    eprintln!(
        "mesh view: screenshots in {}",
        dir.join("console-mesh-view*.png").display()
    );
    client.close().await.unwrap();
    drop(driver);
    publisher.abort();
    for s in robots {
        s.close().await.unwrap();
    }
    rig.stop().await;
}
