//! A real browser: headless Chromium driven through chromedriver (Debian packages
//! `chromium` and `chromium-driver`, installed by `scripts/test.sh`) with fantoccini.
//! Without them the test says SKIPPED — except under CI (`CI=true`), where it fails.

use std::process::Stdio;
use std::time::{Duration, Instant};

use fantoccini::actions::{InputSource, KeyAction, KeyActions};
use fantoccini::{ClientBuilder, Locator};
use hyper_util::client::legacy::connect::HttpConnector;
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{Command, Envelope, RobotId, decode};
use tokio::sync::mpsc;

use crate::{PASSWORD, Rig, publish_robot, within};

fn find_program(names: &[&str]) -> Option<String> {
    let path = std::env::var_os("PATH")?;
    for dir in std::env::split_paths(&path) {
        for name in names {
            let candidate = dir.join(name);
            if candidate.is_file() {
                return Some(candidate.to_string_lossy().into_owned());
            }
        }
    }
    None
}

/// chromedriver on a free port, killed on drop.
pub(crate) struct Driver {
    child: tokio::process::Child,
    url: String,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.start_kill();
    }
}

async fn start_driver(chromedriver: &str) -> Driver {
    let port = crate::free_port();
    let child = tokio::process::Command::new(chromedriver)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let url = format!("http://127.0.0.1:{port}");
    let status = format!("{url}/status");
    within("chromedriver ready", async {
        loop {
            if let Ok(r) = reqwest::get(&status).await
                && r.status().is_success()
            {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    Driver { child, url }
}

/// Chromium and chromedriver, found on PATH.
pub(crate) struct Browser {
    chromium: String,
    chromedriver: String,
}

impl Browser {
    /// `None` (and a SKIPPED line) when they are not installed — except under CI
    /// (`CI=true`), where that fails the test.
    pub(crate) fn find() -> Option<Browser> {
        let (Some(chromium), Some(chromedriver)) = (
            find_program(&["chromium", "chromium-browser", "google-chrome"]),
            find_program(&["chromedriver"]),
        ) else {
            let msg = "chromium and chromedriver are not installed (Debian: chromium chromium-driver; scripts/test.sh installs them)";
            if std::env::var("CI").is_ok_and(|v| v == "true") {
                panic!("{msg}");
            }
            eprintln!("SKIPPED browser test: {msg}");
            return None;
        };
        Some(Browser {
            chromium,
            chromedriver,
        })
    }

    /// A headless browser session (and its chromedriver, killed on drop).
    pub(crate) async fn open(&self) -> (fantoccini::Client, Driver) {
        let driver = start_driver(&self.chromedriver).await;
        let mut caps = serde_json::Map::new();
        caps.insert(
            "goog:chromeOptions".to_owned(),
            serde_json::json!({
                "binary": self.chromium,
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1000"]
            }),
        );
        let client = within(
            "browser session",
            ClientBuilder::new(HttpConnector::new())
                .capabilities(caps)
                .connect(&driver.url),
        )
        .await
        .unwrap();
        (client, driver)
    }
}

/// The robots keep reporting in the background every 100 ms, as real ones do: robot
/// `i + 1` through `sessions[i]` with `report(session, mission, id, seq)`.
pub(crate) fn keep_reporting<F, Fut>(
    sessions: &[zenoh::Session],
    mission: &meshslam_wire::MissionId,
    report: F,
) -> tokio::task::JoinHandle<()>
where
    F: Fn(zenoh::Session, meshslam_wire::MissionId, u16, u64) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = ()> + Send,
{
    let sessions = sessions.to_vec();
    let mission = mission.clone();
    tokio::spawn(async move {
        let mut seq = 0;
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        loop {
            tick.tick().await;
            seq += 1;
            for (i, s) in sessions.iter().enumerate() {
                report(s.clone(), mission.clone(), i as u16 + 1, seq).await;
            }
        }
    })
}

/// Types the password into the login panel of the loaded page and logs in.
pub(crate) async fn log_in(client: &fantoccini::Client) {
    client
        .wait()
        .at_most(Duration::from_secs(5))
        .for_element(Locator::Css("#login-panel:not([hidden]) #login-password"))
        .await
        .unwrap()
        .send_keys(PASSWORD)
        .await
        .unwrap();
    client
        .find(Locator::Css("#login-button"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

/// The commands robot `id` receives on the mesh.
pub(crate) async fn commands_to(
    session: &zenoh::Session,
    mission: &meshslam_wire::MissionId,
    id: u16,
) -> (
    zenoh::pubsub::Subscriber<()>,
    mpsc::Receiver<Envelope<Command>>,
) {
    let (tx, rx) = mpsc::channel::<Envelope<Command>>(256);
    let sub = session
        .declare_subscriber(keys::robot(mission, RobotId(id), Topic::Cmd))
        .callback(move |sample| {
            if let Ok(env) = decode::<Command>(&sample.payload().to_bytes()) {
                let _ = tx.try_send(env);
            }
        })
        .await
        .unwrap();
    (sub, rx)
}

/// Focuses the map and holds W: the selected robot (robot 1 by default) must receive
/// forward twists; after the key is released the commands stop and the last one expires
/// within the console's 500 ms deadman. Returns the time from key-down to the first
/// twist on the mesh.
pub(crate) async fn drive_with_w(
    client: &fantoccini::Client,
    rx: &mut mpsc::Receiver<Envelope<Command>>,
) -> Duration {
    client
        .find(Locator::Css("#map"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    while rx.try_recv().is_ok() {}
    client
        .perform_actions(KeyActions::new("kbd".to_owned()).then(KeyAction::Down { value: 'w' }))
        .await
        .unwrap();
    let pressed = Instant::now();
    let first = within("a teleop command from the browser", async {
        loop {
            let env = rx.recv().await.unwrap();
            if let Command::Teleop { v_mps, .. } = env.payload {
                return (env, v_mps);
            }
        }
    })
    .await;
    let first_after = pressed.elapsed();
    assert!(first.1 > 0.0, "W drives forward, got {} m/s", first.1);
    client
        .perform_actions(KeyActions::new("kbd".to_owned()).then(KeyAction::Up { value: 'w' }))
        .await
        .unwrap();
    let released = Instant::now();
    // After the key is released the commands stop; the last one expires within the
    // console's 500 ms deadman, so the robot stops by itself.
    let mut last: Option<Envelope<Command>> = None;
    while let Ok(Some(env)) = tokio::time::timeout(Duration::from_millis(700), rx.recv()).await {
        assert!(
            released.elapsed() < Duration::from_secs(2),
            "commands kept coming after the key was released"
        );
        last = Some(env);
    }
    if let Some(env) = last {
        let ttl = env.payload.ttl_ns(env.stamp_ns).unwrap();
        assert!(ttl <= 500_000_000, "ttl {ttl} ns");
    }

    first_after
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_logs_in_sees_three_robots_and_drives_one_with_the_keyboard() {
    let Some(browser) = Browser::find() else {
        return;
    };
    let rig = Rig::new("console-browser").await;
    let robots = [
        rig.robot_session(1).await,
        rig.robot_session(2).await,
        rig.robot_session(3).await,
    ];
    let (_sub, mut rx) = commands_to(&robots[0], &rig.mission, 1).await;
    let publisher = keep_reporting(&robots, &rig.mission, |s, m, id, seq| async move {
        publish_robot(&s, &m, id, seq).await;
    });

    let (client, driver) = browser.open().await;
    client.goto(&rig.base).await.unwrap();
    let started = Instant::now();
    log_in(&client).await;
    // Three robots within 5 s of logging in.
    client
        .wait()
        .at_most(Duration::from_secs(5))
        .for_element(Locator::Css("#robots tbody tr:nth-child(3)"))
        .await
        .unwrap();
    let rows = client
        .find_all(Locator::Css("#robots tbody tr"))
        .await
        .unwrap();
    assert_eq!(rows.len(), 3);
    eprintln!(
        "browser: login to 3 robots shown in {:?}",
        started.elapsed()
    );

    drive_with_w(&client, &mut rx).await;

    // A global map appears on the canvas, and the export links download it with the
    // browser's session: a binary PGM and the map_server YAML naming it.
    within("the map on the page", async {
        loop {
            crate::map::publish_map(&robots[0], &rig.mission, 1).await;
            let stats = client
                .find(Locator::Css("#map-stats"))
                .await
                .unwrap()
                .text()
                .await
                .unwrap();
            if stats.contains("2/2 tiles") {
                return;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    })
    .await;
    let fetched = client
        .execute_async(
            r#"const done = arguments[arguments.length - 1];
            const pgm = document.getElementById("export-map-pgm").getAttribute("href");
            const yaml = document.getElementById("export-map-yaml").getAttribute("href");
            Promise.all([fetch(pgm).then(r => r.arrayBuffer()), fetch(yaml).then(r => r.text())])
              .then(([p, y]) => done([Array.from(new Uint8Array(p).slice(0, 3)), new Uint8Array(p).length, y]))
              .catch(e => done(String(e)));"#,
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(
        fetched[0],
        serde_json::json!([b'P', b'5', b'\n']),
        "{fetched}"
    );
    assert!(fetched[1].as_u64().unwrap() > 4 * 64 * 64, "{fetched}");
    assert!(
        fetched[2]
            .as_str()
            .unwrap()
            .contains("image: console-browser-map.pgm"),
        "{fetched}"
    );

    let png = client.screenshot().await.unwrap();
    assert!(png.starts_with(b"\x89PNG"), "a PNG screenshot");
    let shot = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("console-browser.png");
    std::fs::write(&shot, &png).unwrap();
    eprintln!("browser: screenshot in {}", shot.display());
    client.close().await.unwrap();
    drop(driver);
    publisher.abort();
    for s in robots {
        s.close().await.unwrap();
    }
    rig.stop().await;
}
