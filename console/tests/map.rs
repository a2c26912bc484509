//! The global map and map marks: a master robot publishes a global map summary and its
//! tiles on the mesh; the console's state, event stream and exports (ROS map_server PGM +
//! YAML, PNG) show it; the operator places and removes marks, which a robot receives.

use std::time::Duration;

use meshslam_wire::keys;
use meshslam_wire::msg::map::{TILE_CELLS, UNKNOWN_CELL};
use meshslam_wire::{
    Envelope, Frame, GlobalMapSummary, GlobalMapTile, MapMark, MapVersion, MarkKind, NodeId,
    RobotId, TileRef, decode, encode,
};
use reqwest::StatusCode;
use reqwest::header::COOKIE;
use tokio::sync::mpsc;

use crate::{Rig, within};

const SIDE: usize = TILE_CELLS as usize;

/// Tile (0, 0): a wall along its bottom row, free above it, unknown right half.
fn tile_cells() -> Vec<u8> {
    let mut cells = vec![0u8; SIDE * SIDE];
    for (i, c) in cells.iter_mut().enumerate() {
        let (row, col) = (i / SIDE, i % SIDE);
        *c = if col >= SIDE / 2 {
            UNKNOWN_CELL
        } else if row == 0 {
            100
        } else {
            0
        };
    }
    cells
}

pub(crate) async fn publish_map(
    session: &zenoh::Session,
    mission: &meshslam_wire::MissionId,
    seq: u64,
) {
    let cells = tile_cells();
    publish_map_of(
        session,
        mission,
        seq,
        &[((0, 0), &cells), ((-1, 1), &cells)],
    )
    .await;
}

/// A master's map version 7 (robot 1) made of `tiles` (`(tx, ty)` and its cells).
pub(crate) async fn publish_map_of(
    session: &zenoh::Session,
    mission: &meshslam_wire::MissionId,
    seq: u64,
    tiles: &[((i32, i32), &[u8])],
) {
    let me = NodeId::Robot(RobotId(1));
    let tiles = tiles
        .iter()
        .map(|&((tx, ty), cells)| GlobalMapTile::new(7, tx, ty, 0.1, cells).unwrap())
        .collect::<Vec<_>>();
    let summary = GlobalMapSummary {
        version: MapVersion {
            version: 7,
            digest: [0xab; 32],
        },
        master: RobotId(1),
        resolution_m: 0.1,
        submap_count: 6,
        constraint_count: 2,
        tiles: tiles
            .iter()
            .map(|t| TileRef {
                tx: t.tx,
                ty: t.ty,
                hash: t.hash,
            })
            .collect(),
        robots: Vec::new(),
    };
    let bytes = encode(&Envelope::new(me, seq, 1, summary)).unwrap();
    session.put(keys::global_map(mission), bytes).await.unwrap();
    for t in tiles {
        let key = keys::global_map_tile(mission, t.tx, t.ty);
        let bytes = encode(&Envelope::new(me, seq, 1, t)).unwrap();
        session.put(key, bytes).await.unwrap();
    }
}

/// Tile (`tx`, `ty`) of a made-up building: free floor, walls every 4 m in x and 3 m in y
/// with 1 m doorways, and scattered rubble cells (a fixed pseudo-random pattern).
pub(crate) fn site_tile_cells(tx: i32, ty: i32) -> Vec<u8> {
    let side = SIDE as i32;
    let mut state = (tx as u32).wrapping_mul(73_856_093) ^ (ty as u32).wrapping_mul(19_349_663);
    (0..SIDE * SIDE)
        .map(|i| {
            let (row, col) = ((i / SIDE) as i32, (i % SIDE) as i32);
            let (x, y) = (tx * side + col, ty * side + row);
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let wall_x = x.rem_euclid(40) == 0 && y.rem_euclid(30) >= 10;
            let wall_y = y.rem_euclid(30) == 0 && x.rem_euclid(40) >= 10;
            if wall_x || wall_y || state >> 24 < 3 {
                100
            } else {
                0
            }
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_global_map_is_shown_and_exported_and_marks_reach_the_robots() {
    let rig = Rig::new("console-map").await;
    let (cookie, csrf) = rig.login().await;
    let robot = rig.robot_session(1).await;
    let get = |path: &str| {
        rig.http
            .get(format!("{}{path}", rig.base))
            .header(COOKIE, &cookie)
            .send()
    };
    // Before any map: the exports say there is none.
    let r = get("/api/export/map.pgm").await.unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    assert!(r.text().await.unwrap().contains("no global map yet"));

    within("the map at the console", async {
        let mut seq = 0;
        loop {
            seq += 1;
            publish_map(&robot, &rig.mission, seq).await;
            let tiles = rig
                .console()
                .state
                .lock()
                .unwrap()
                .global_map()
                .tile_count();
            if tiles == 2 {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    // The snapshot carries the geometry and both tiles (base64 map_server pixels).
    let state: serde_json::Value = get("/api/state").await.unwrap().json().await.unwrap();
    assert_eq!(state["map_image"]["version"], 7);
    assert_eq!(state["map_image"]["tiles"].as_array().unwrap().len(), 2);
    assert_eq!(state["tiles"].as_array().unwrap().len(), 2);
    assert_eq!(state["map"]["version"], 7);

    // PGM + YAML: tiles (-1, 1) and (0, 0) make a 128 x 128 image whose origin is the
    // lower-left corner of tile (-1, 0) (which is all unknown).
    let pgm = get("/api/export/map.pgm")
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    assert!(pgm.starts_with(b"P5\n"), "binary PGM");
    let text = String::from_utf8_lossy(&pgm[..64]).to_string();
    let dims: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .take(3)
        .collect();
    assert_eq!(dims[1], format!("{} {}", 2 * SIDE, 2 * SIDE), "{text}");
    assert_eq!(dims[2], "255");
    let pixels = &pgm[pgm.len() - 4 * SIDE * SIDE..];
    let px = |col: usize, row_from_top: usize| pixels[row_from_top * 2 * SIDE + col];
    // Bottom image row = tile (0, 0)'s row 0: the wall (0) on its left half, unknown right.
    assert_eq!(px(SIDE, 2 * SIDE - 1), 0);
    assert_eq!(px(SIDE + SIDE / 2, 2 * SIDE - 1), 205);
    assert_eq!(px(SIDE, 2 * SIDE - 2), 254, "free above the wall");
    assert_eq!(px(0, 2 * SIDE - 1), 205, "tile (-1, 0) is not in the map");
    assert_eq!(px(0, SIDE - 1), 0, "tile (-1, 1)'s wall row");
    let yaml = get("/api/export/map.yaml")
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(yaml.contains("image: console-map-map.pgm\n"), "{yaml}");
    assert!(yaml.contains("resolution: 0.1\n"), "{yaml}");
    assert!(yaml.contains("origin: [-6.4, 0, 0.0]"), "{yaml}");
    assert!(yaml.contains("occupied_thresh: 0.65") && yaml.contains("free_thresh: 0.196"));
    let png = get("/api/export/map.png")
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    assert!(png.starts_with(&[0x89, b'P', b'N', b'G']));

    // Marks: login + CSRF, published on mark/<id>, received by a robot.
    let (tx, mut rx) = mpsc::channel::<Envelope<MapMark>>(16);
    let _sub = robot
        .declare_subscriber(keys::all_marks(&rig.mission))
        .callback(move |sample| {
            if let Ok(env) = decode::<MapMark>(&sample.payload().to_bytes()) {
                let _ = tx.try_send(env);
            }
        })
        .await
        .unwrap();
    let mark = serde_json::json!({"kind": "danger_zone", "x_m": 2.0, "y_m": 3.0, "radius_m": 1.5, "label": "gas"});
    let r = rig
        .http
        .post(format!("{}/api/marks", rig.base))
        .json(&mark)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let r = rig
        .http
        .post(format!("{}/api/marks", rig.base))
        .header(COOKIE, &cookie)
        .json(&mark)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN, "no CSRF token");
    let post = |path: String, body: serde_json::Value| {
        rig.http
            .post(format!("{}{path}", rig.base))
            .header(COOKIE, &cookie)
            .header("X-CSRF-Token", &csrf)
            .json(&body)
            .send()
    };
    let r = post(
        "/api/marks".to_owned(),
        serde_json::json!({"kind": "lava", "x_m": 0, "y_m": 0}),
    )
    .await
    .unwrap();
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    assert!(r.text().await.unwrap().contains("lava"));
    // The robot's subscription may take a moment to reach the relay: place until it hears.
    let (placed, got) = within("the mark at the robot", async {
        loop {
            let r = post("/api/marks".to_owned(), mark.clone()).await.unwrap();
            assert_eq!(r.status(), StatusCode::OK);
            let placed: serde_json::Value = r.json().await.unwrap();
            if let Ok(Some(env)) = tokio::time::timeout(Duration::from_millis(300), rx.recv()).await
            {
                return (placed, env);
            }
        }
    })
    .await;
    assert_eq!(got.sender, NodeId::Console(1));
    let m = got.payload;
    assert_eq!(
        (m.kind, m.x_m, m.y_m, m.radius_m, m.frame, m.removed),
        (MarkKind::DangerZone, 2.0, 3.0, 1.5, Frame::Global, false)
    );
    assert_eq!(m.label, "gas");
    assert_eq!(placed["kind"], "danger_zone");
    assert_eq!(
        placed["frame"], "map",
        "a global map exists, so marks are in its frame"
    );
    while rx.try_recv().is_ok() {}
    let id = m.id;
    let r = post(format!("/api/marks/{id}/remove"), serde_json::json!({}))
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let removed = within("the removal at the robot", async {
        loop {
            let env = rx.recv().await.unwrap();
            if env.payload.id == id {
                return env.payload;
            }
        }
    })
    .await;
    assert!(removed.removed);
    let r = post("/api/marks/999999/remove".to_owned(), serde_json::json!({}))
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    robot.close().await.unwrap();
    rig.stop().await;
}
