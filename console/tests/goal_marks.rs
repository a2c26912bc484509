//! Goal marks for a robot: in a real browser the marks form's "for" choice follows the
//! robot selected for commands, and a ctrl+click puts a `MapMark` for that robot on the
//! mesh (agent/src/node/marks.rs); "any robot" places a goal for none, which the master's
//! task split hands to one robot (agent/src/node/assignment.rs), and the marks table
//! names the robot once a master's split says who took it. Over HTTP, a `for_robot`
//! that is not a robot id is a 400 naming the field.

use std::time::{Duration, Instant};

use fantoccini::actions::{
    Actions, InputSource, KeyAction, KeyActions, MOUSE_BUTTON_LEFT, MouseActions, PointerAction,
};
use fantoccini::key::Key;
use fantoccini::{Client, Locator};
use meshslam_wire::keys;
use meshslam_wire::{Envelope, Frame, MapMark, MarkKind, NodeId, RobotId, encode};
use reqwest::StatusCode;
use reqwest::header::COOKIE;
use tokio::sync::mpsc;

use crate::browser::{Browser, keep_reporting, log_in};
use crate::{Rig, publish_robot, within};

/// The map marks a robot hears on the mesh.
async fn marks_heard(
    session: &zenoh::Session,
    mission: &meshslam_wire::MissionId,
) -> (
    zenoh::pubsub::Subscriber<()>,
    mpsc::Receiver<Envelope<MapMark>>,
) {
    crate::merge_review::heard(session, keys::all_marks(mission)).await
}

/// The marks form's robot choice: its options, value and whether it is enabled, and the
/// robot selected for commands.
const FORM_JS: &str = r#"
const s = document.getElementById("mark-robot");
return { options: [...s.options].map((o) => o.value), value: s.value, disabled: s.disabled,
         selected: document.getElementById("selected").textContent };
"#;

/// Ctrl+click on the map, `(dx, dy)` CSS pixels from its centre.
async fn ctrl_click_map(client: &Client, dx_px: f64, dy_px: f64) {
    let map = client.find(Locator::Css("#map")).await.unwrap();
    let ctrl = char::from(Key::Control);
    let keys = KeyActions::new("keyboard".to_owned())
        .then(KeyAction::Down { value: ctrl })
        .then(KeyAction::Pause {
            duration: Duration::ZERO,
        })
        .then(KeyAction::Pause {
            duration: Duration::ZERO,
        })
        .then(KeyAction::Up { value: ctrl });
    let mouse = MouseActions::new("mouse".to_owned())
        .then(PointerAction::MoveToElement {
            element: map,
            duration: None,
            x: dx_px,
            y: dy_px,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::Pause {
            duration: Duration::ZERO,
        });
    client
        .perform_actions(Actions::from(keys).and(mouse))
        .await
        .unwrap();
    client.release_actions().await.unwrap();
}

/// The next goal mark heard that is not `seen` (the console republishes its live marks
/// every 5 s, which also covers a subscription that reached the relay late).
async fn next_goal(rx: &mut mpsc::Receiver<Envelope<MapMark>>, seen: &[u32]) -> Envelope<MapMark> {
    within("a new goal mark on the mesh", async {
        loop {
            let env = rx.recv().await.unwrap();
            if env.payload.kind == MarkKind::Goal && !seen.contains(&env.payload.id) {
                return env;
            }
        }
    })
    .await
}

/// The "robot" cell of mark `id` in the marks table, once it shows (the table is rebuilt
/// with every update: a cell found just before a rebuild is stale, so it is looked up again).
async fn robot_cell(client: &Client, id: u32) -> String {
    let css = format!("#marks tbody tr[data-mark=\"{id}\"] td.mark-robot");
    within(&format!("the robot cell of mark {id}"), async {
        loop {
            let cell = client
                .wait()
                .at_most(Duration::from_secs(5))
                .for_element(Locator::Css(&css))
                .await
                .unwrap();
            if let Ok(text) = cell.text().await {
                return text;
            }
        }
    })
    .await
}

/// Clicks robot `id`'s row in the robots table until it is the robot selected for
/// commands (the table is rebuilt with every update, which can swallow a click); returns
/// the form then.
async fn select_for_commands(client: &Client, id: u16) -> serde_json::Value {
    within(&format!("robot {id} selected for commands"), async {
        loop {
            if let Ok(row) = client
                .find(Locator::Css(&format!(
                    "#robots tbody tr[data-robot=\"{id}\"]"
                )))
                .await
            {
                let _ = row.click().await;
            }
            let form = client.execute(FORM_JS, vec![]).await.unwrap();
            if form["selected"] == format!("robot {id}") {
                return form;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_placed_in_the_browser_for_robot_2_reaches_the_mesh_naming_robot_2() {
    let Some(browser) = Browser::find() else {
        return;
    };
    let rig = Rig::new("console-goal-ui").await;
    let robots = [
        rig.robot_session(1).await,
        rig.robot_session(2).await,
        rig.robot_session(3).await,
    ];
    let (_sub, mut marks) = marks_heard(&robots[1], &rig.mission).await;
    let publisher = keep_reporting(&robots, &rig.mission, |s, m, id, seq| async move {
        publish_robot(&s, &m, id, seq).await;
    });

    let (client, driver) = browser.open().await;
    client.goto(&rig.base).await.unwrap();
    log_in(&client).await;

    // The form lists every robot; for a goal it defaults to the robot selected for
    // commands (robot 1, the first one seen).
    let form = within("the three robots in the marks form", async {
        loop {
            let form = client.execute(FORM_JS, vec![]).await.unwrap();
            if form["options"] == serde_json::json!(["", "1", "2", "3"]) && form["value"] != "" {
                return form;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    assert_eq!(form["value"], "1", "{form}");
    assert_eq!(form["disabled"], false, "{form}");
    assert_eq!(form["selected"], "robot 1", "{form}");

    // Selecting robot 2 for commands makes it the goal's robot.
    let form = select_for_commands(&client, 2).await;
    assert_eq!(form["value"], "2", "{form}");

    // Ctrl+click 60 px right of and 30 px above the map's centre: a goal for robot 2 there.
    let css_to_canvas = client
        .execute(
            r#"const c = document.getElementById("map"); return c.width / c.clientWidth;"#,
            vec![],
        )
        .await
        .unwrap()
        .as_f64()
        .unwrap();
    let clicked = Instant::now();
    ctrl_click_map(&client, 60.0, -30.0).await;
    let got = next_goal(&mut marks, &[]).await;
    eprintln!(
        "goal marks: ctrl+click to the goal on the mesh in {:?}",
        clicked.elapsed()
    );
    assert_eq!(got.sender, NodeId::Console(1));
    let goal = got.payload;
    assert_eq!(
        (goal.kind, goal.for_robot, goal.frame, goal.removed),
        (MarkKind::Goal, Some(RobotId(2)), Frame::Local, false),
        "{goal:?}"
    );
    // 30 px per metre at the default zoom, the map's centre at (0, 0).
    let want_m = [60.0 * css_to_canvas / 30.0, 30.0 * css_to_canvas / 30.0];
    assert!(
        (f64::from(goal.x_m) - want_m[0]).abs() < 0.1
            && (f64::from(goal.y_m) - want_m[1]).abs() < 0.1,
        "placed at ({}, {}), clicked at {want_m:?}",
        goal.x_m,
        goal.y_m
    );
    assert_eq!(robot_cell(&client, goal.id).await, "robot 2");
    let status = client
        .find(Locator::Css("#command-status"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(status, "goal mark placed for robot 2");

    // "any robot": a goal for no robot, for the master's task split to hand out.
    client
        .find(Locator::Css("#mark-robot"))
        .await
        .unwrap()
        .select_by_value("")
        .await
        .unwrap();
    ctrl_click_map(&client, -60.0, 30.0).await;
    let held = next_goal(&mut marks, &[goal.id]).await.payload;
    assert_eq!(
        (held.kind, held.for_robot),
        (MarkKind::Goal, None),
        "{held:?}"
    );
    assert_eq!(
        robot_cell(&client, held.id).await,
        "any (waiting for the task split)"
    );
    // Robot 1, master, hands it to robot 3 in its task split: the table names the taker.
    let assignment = {
        let mut a = meshslam_wire::samples::frontier_assignment();
        a.master = RobotId(1);
        a.valid_for_ms = 60_000;
        a.goals = vec![meshslam_wire::AssignedGoal {
            robot: RobotId(3),
            mark: Some(held.id),
            gain_m2: 0.0,
            shared: false,
            ..a.goals[0]
        }];
        a.unreachable.clear();
        a.unplaced.clear();
        encode(&Envelope::new(NodeId::Robot(RobotId(1)), 1, 1, a)).unwrap()
    };
    robots[0]
        .put(keys::frontier_assignment(&rig.mission), assignment)
        .await
        .unwrap();
    within("the taker in the marks table", async {
        loop {
            if robot_cell(&client, held.id).await == "any → robot 3" {
                return;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    // The operator's pick stays while the selection for commands changes.
    let form = select_for_commands(&client, 3).await;
    assert_eq!(form["value"], "", "{form}");

    // A danger zone is for every robot: the choice is off.
    client
        .find(Locator::Css("#mark-kind"))
        .await
        .unwrap()
        .select_by_value("danger_zone")
        .await
        .unwrap();
    let form = client.execute(FORM_JS, vec![]).await.unwrap();
    assert_eq!(
        (&form["disabled"], &form["value"]),
        (&serde_json::json!(true), &serde_json::json!("")),
        "{form}"
    );

    let png = client.screenshot().await.unwrap();
    let shot = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("console-goal-marks.png");
    std::fs::write(&shot, &png).unwrap();
    eprintln!("goal marks: screenshot in {}", shot.display());
    client.close().await.unwrap();
    drop(driver);
    publisher.abort();
    for s in robots {
        s.close().await.unwrap();
    }
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mark_for_robot_must_name_a_robot_id_and_a_goal_for_none_is_accepted() {
    let rig = Rig::new("console-goal-http").await;
    let (cookie, csrf) = rig.login().await;
    let place = |for_robot: Option<serde_json::Value>| {
        let mut body = serde_json::json!({"kind": "goal", "x_m": 1.0, "y_m": 2.0});
        if let Some(v) = for_robot {
            body["for_robot"] = v;
        }
        rig.http
            .post(format!("{}/api/marks", rig.base))
            .header(COOKIE, &cookie)
            .header("X-CSRF-Token", &csrf)
            .json(&body)
            .send()
    };
    for bad in [
        serde_json::json!(0),
        serde_json::json!(-1),
        serde_json::json!(65536),
        serde_json::json!(1.5),
        serde_json::json!("two"),
    ] {
        let r = place(Some(bad.clone())).await.unwrap();
        assert_eq!(r.status(), StatusCode::BAD_REQUEST, "for_robot {bad}");
        let body: serde_json::Value = r.json().await.unwrap();
        let error = body["error"].as_str().unwrap();
        assert!(error.contains("for_robot"), "for_robot {bad}: {error}");
        assert!(error.contains(&bad.to_string()), "for_robot {bad}: {error}");
    }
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
    assert_eq!(
        state["marks"],
        serde_json::json!([]),
        "nothing refused was placed"
    );
    // A goal for a robot, and one for none (absent or null: any robot, for the task split).
    for (for_robot, want) in [
        (Some(serde_json::json!(3)), serde_json::json!(3)),
        (Some(serde_json::json!(65535)), serde_json::json!(65535)),
        (None, serde_json::Value::Null),
        (Some(serde_json::Value::Null), serde_json::Value::Null),
    ] {
        let r = place(for_robot).await.unwrap();
        assert_eq!(r.status(), StatusCode::OK);
        let placed: serde_json::Value = r.json().await.unwrap();
        assert_eq!(
            (&placed["kind"], &placed["for_robot"]),
            (&serde_json::json!("goal"), &want)
        );
    }
    rig.stop().await;
}
