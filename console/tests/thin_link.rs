//! The console on thin links: its mesh link (console - relay) and the operator's browser
//! (a real Chromium) each go through the simulator's userspace forwarder (a real TCP
//! proxy) limited to 100 kbit/s each way with 20 ms of delay, while ten robots report at
//! 10 Hz with scans and the master publishes a 30-tile global map. The operator must still log in and see every robot quickly, see
//! poses that stay fresh (no queue building up on the link), see the whole map, and drive
//! a robot with the keyboard.

use std::sync::Arc;
use std::time::{Duration, Instant};

use meshslam_sim::impair::{
    Forwarder, ForwarderConfig, Impairment, LinkImpairment, Target, Transport,
};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{Envelope, Frame, MissionId, NodeId, PoseEstimate, RobotId, encode};

use crate::browser::{Browser, commands_to, drive_with_w, log_in};
use crate::map::{publish_map_of, site_tile_cells};
use crate::{Rig, half_circle_scan, robot_status, within};

const ROBOTS: u16 = 10;
const LINK_KBPS: f64 = 100.0;

/// What a real agent sends the console: pose and scan at 10 Hz, status at 1 Hz. The pose's
/// y is the time since `t0` in seconds, so the browser's copy tells how old it is.
async fn report(session: zenoh::Session, mission: MissionId, id: u16, t0: Instant) {
    let me = NodeId::Robot(RobotId(id));
    let robot = RobotId(id);
    // Alive on the mesh, as an agent is (the console's scan windows close as soon as every
    // live robot delivered a scan).
    let _token = session
        .liveliness()
        .declare_token(keys::alive(&mission, me))
        .await
        .unwrap();
    let ranges: Vec<f32> = (0..181)
        .map(|i| 2.0 + (i as f32 * 0.05 + f32::from(id)).sin())
        .collect();
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    for seq in 0u64.. {
        tick.tick().await;
        let pose = PoseEstimate {
            x_m: f32::from(id),
            y_m: t0.elapsed().as_secs_f32(),
            theta_rad: 0.0,
            covariance: [0.01, 0.0, 0.0, 0.01, 0.0, 0.001],
            frame: Frame::Local,
        };
        let bytes = encode(&Envelope::new(me, seq, 1, pose)).unwrap();
        session
            .put(keys::robot(&mission, robot, Topic::Pose), bytes)
            .await
            .unwrap();
        let scan = half_circle_scan(&ranges);
        let bytes = encode(&Envelope::new(me, seq, 1, scan)).unwrap();
        session
            .put(keys::robot(&mission, robot, Topic::Scan), bytes)
            .await
            .unwrap();
        if seq % 10 == 0 {
            let status = robot_status(id);
            let bytes = encode(&Envelope::new(me, seq, 1, status)).unwrap();
            session
                .put(keys::robot(&mission, robot, Topic::Status), bytes)
                .await
                .unwrap();
        }
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ui_stays_usable_through_a_100_kbit_link_with_ten_robots() {
    let Some(browser) = Browser::find() else {
        return;
    };
    // Both of the console's links are thin: the mesh (console - relay) and the
    // operator's browser (browser - console), 100 kbit/s each way, 20 ms.
    let forwarder = Arc::new(Forwarder::new(ForwarderConfig::default()));
    let thin = LinkImpairment {
        delay_ms: 20.0,
        rate_kbps: Some(LINK_KBPS),
        loss: 0.0,
        cut: false,
    };
    // The console's defaults (250 ms updates, the stream budget), not the tests' fast ones.
    let rig = Rig::behind(
        "console-thin",
        |c| {
            let defaults = meshslam_console::ConsoleConfig::default();
            c.ui.update_period_ms = defaults.ui.update_period_ms;
            c.pose_rate_hz = defaults.pose_rate_hz;
        },
        &forwarder,
    )
    .await;
    forwarder
        .apply(&Target::link("console", "relay"), &thin)
        .unwrap();
    let link = forwarder
        .add_link(
            "browser",
            "console",
            Transport::Tcp,
            rig.console().http_addr,
        )
        .await
        .unwrap();
    forwarder
        .apply(&Target::link("browser", "console"), &thin)
        .unwrap();
    let t0 = Instant::now();
    let mut sessions = Vec::new();
    let mut reporters = Vec::new();
    for id in 1..=ROBOTS {
        let s = rig.robot_session(id).await;
        reporters.push(tokio::spawn(report(s.clone(), rig.mission.clone(), id, t0)));
        sessions.push(s);
    }
    let (_sub, mut commands) = commands_to(&sessions[0], &rig.mission, 1).await;

    let (client, driver) = browser.open().await;
    let started = Instant::now();
    client
        .goto(&format!("http://{}/", link.listen_addr))
        .await
        .unwrap();
    log_in(&client).await;
    let n = ROBOTS;
    let last_row = format!("#robots tbody tr:nth-child({n})");
    client
        .wait()
        .at_most(Duration::from_secs(5))
        .for_element(fantoccini::Locator::Css(&last_row))
        .await
        .unwrap();
    let robots_shown = started.elapsed();
    eprintln!("thin link: page, login and {n} robots in {robots_shown:?}");

    // A 6 x 5-tile global map (30 tiles of 64 x 64 cells at 10 cm: 38 m x 32 m).
    let cells: Vec<((i32, i32), Vec<u8>)> = (0..6)
        .flat_map(|tx| (0..5).map(move |ty| ((tx, ty), site_tile_cells(tx, ty))))
        .collect();
    let tiles: Vec<((i32, i32), &[u8])> = cells.iter().map(|(k, c)| (*k, c.as_slice())).collect();
    let map_published = Instant::now();
    let map_shown = within("30 tiles drawn in the browser", async {
        // Published once, and again every 3 s as a master repeats itself.
        let mut published: Option<Instant> = None;
        loop {
            if published.is_none_or(|t| t.elapsed() > Duration::from_secs(3)) {
                publish_map_of(&sessions[0], &rig.mission, 1, &tiles).await;
                published = Some(Instant::now());
            }
            let stats = client
                .find(fantoccini::Locator::Css("#map-stats"))
                .await
                .unwrap()
                .text()
                .await
                .unwrap();
            if stats.contains("30/30 tiles") {
                return map_published.elapsed();
            }
            tokio::time::sleep(Duration::from_millis(250)).await;
        }
    })
    .await;
    eprintln!("thin link: 30-tile map decoded and drawn {map_shown:?} after it was published");

    // How old the poses the page holds are, sampled every 250 ms for 15 s.
    let measure_from = forwarder.stats("browser", "console").unwrap();
    let mesh_from = forwarder.stats("console", "relay").unwrap();
    let window = Instant::now();
    let mut ages_s = Vec::new();
    while window.elapsed() < Duration::from_secs(15) {
        let ys = client
            .execute(
                "return [...S.robots.values()].map((r) => r.pose ? r.pose[1] : null);",
                vec![],
            )
            .await
            .unwrap();
        let now_s = t0.elapsed().as_secs_f64();
        let ys = ys.as_array().unwrap();
        assert_eq!(ys.len(), usize::from(ROBOTS), "{ys:?}");
        for y in ys {
            ages_s.push(now_s - y.as_f64().expect("every robot has a pose"));
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    let measured_s = window.elapsed().as_secs_f64();
    let to_browser_bytes =
        forwarder.stats("browser", "console").unwrap().reverse_bytes - measure_from.reverse_bytes;
    let into_console_bytes =
        forwarder.stats("console", "relay").unwrap().reverse_bytes - mesh_from.reverse_bytes;
    let last_third = ages_s.len() - ages_s.len() / 3;
    let late_mean_s = ages_s[last_third..].iter().sum::<f64>() / (ages_s.len() / 3) as f64;
    ages_s.sort_by(f64::total_cmp);
    let (p50, p95, max) = (
        percentile(&ages_s, 0.5),
        percentile(&ages_s, 0.95),
        percentile(&ages_s, 1.0),
    );
    eprintln!(
        "thin link: mesh -> console {:.1} kB/s, console -> browser {:.1} kB/s; pose age in the page p50 {p50:.2} s, p95 {p95:.2} s, max {max:.2} s, mean over the last 5 s {late_mean_s:.2} s",
        into_console_bytes as f64 / measured_s / 1000.0,
        to_browser_bytes as f64 / measured_s / 1000.0
    );
    // Fresh: the operator sees where the robots are now, not where they were; and the
    // age does not grow (no queue building up on the link).
    assert!(p95 < 1.5, "poses {p95:.2} s old (p95)");
    assert!(late_mean_s < 1.0, "poses {late_mean_s:.2} s old at the end");

    // Driving through the thin link: the first twist reaches the robot quickly, and the
    // robot stops by itself when the key is let go.
    let first_twist = drive_with_w(&client, &mut commands).await;
    eprintln!("thin link: key down to the first twist on the mesh {first_twist:?}");
    assert!(
        first_twist < Duration::from_secs(1),
        "first twist after {first_twist:?}"
    );

    client.close().await.unwrap();
    drop(driver);
    for r in reporters {
        r.abort();
    }
    for s in sessions {
        s.close().await.unwrap();
    }
    rig.stop().await;
}
