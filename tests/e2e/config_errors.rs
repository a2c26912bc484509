//! Test 7: bad config files and flags exit with code 2 and name the offending key.

use std::process::Output;

use crate::support::{binary, endpoint, free_port, tempdir};

async fn run(bin: &str, args: &[&str]) -> Output {
    tokio::time::timeout(
        std::time::Duration::from_secs(30),
        tokio::process::Command::new(binary(bin))
            .args(args)
            .kill_on_drop(true)
            .output(),
    )
    .await
    .expect("the binary exits within 30 s")
    .expect("run the binary")
}

fn assert_exit2_naming(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(stderr.contains(needle), "expected {needle:?} in: {stderr}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_configs_exit_2_and_name_the_key() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let file = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path.to_string_lossy().into_owned()
    };

    let unknown = file(
        "unknown.toml",
        "robot_id = 2\n[rates]\nscan_hz = 5.0\nscna_hz = 1.0\n",
    );
    assert_exit2_naming(
        &run("meshslam-agent", &["--config", &unknown]).await,
        "scna_hz",
    );

    let bad_value = file("bad.toml", "[rates]\nscan_hz = -3.0\n");
    assert_exit2_naming(
        &run("meshslam-agent", &["--config", &bad_value]).await,
        "rates.scan_hz",
    );

    let bad_type = file("type.toml", "robot_id = \"two\"\n");
    assert_exit2_naming(
        &run("meshslam-agent", &["--config", &bad_type]).await,
        "robot_id",
    );

    let bad_endpoint = file("ep.toml", "[mesh]\nconnect = [\"127.0.0.1:7447\"]\n");
    assert_exit2_naming(
        &run("meshslam-agent", &["--config", &bad_endpoint]).await,
        "mesh.connect[0]",
    );

    assert_exit2_naming(
        &run("meshslam-agent", &["--config", "/nonexistent/agent.toml"]).await,
        "/nonexistent/agent.toml",
    );
    assert_exit2_naming(
        &run("meshslam-agent", &["--bogus-flag"]).await,
        "--bogus-flag",
    );
    assert_exit2_naming(
        &run("meshslam-agent", &["--scan-hz", "fast"]).await,
        "--scan-hz",
    );
    assert_exit2_naming(
        &run("meshslam-agent", &["--mission", "a/b"]).await,
        "mission",
    );
    assert_exit2_naming(
        &run("meshslam-agent", &["--replay", "/nonexistent/log.clf"]).await,
        "drive.file",
    );

    // Nobody listens there: start-up fails within the connect timeout, naming the endpoint.
    let dead = endpoint(free_port());
    let out = run(
        "meshslam-agent",
        &["--connect", &dead, "--connect-timeout-ms", "500"],
    )
    .await;
    assert_exit2_naming(&out, &dead);

    let relay_bad = file("relay.toml", "relay_id = 1\n[mesh]\nlease_ms = 10\n");
    assert_exit2_naming(
        &run("meshslam-relay", &["--config", &relay_bad]).await,
        "mesh.lease_ms",
    );
    let relay_unknown = file("relay2.toml", "relay_id = 1\ntelemetry = 5\n");
    assert_exit2_naming(
        &run("meshslam-relay", &["--config", &relay_unknown]).await,
        "telemetry",
    );
    assert_exit2_naming(
        &run("meshslam-relay", &["--listen", "nonsense"]).await,
        "mesh.listen[0]",
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn print_config_shows_the_effective_layers() {
    let _serial = crate::support::SERIAL.lock().await;
    let dir = tempdir();
    let path = dir.path().join("agent.toml");
    std::fs::write(&path, "robot_id = 4\n[rates]\nscan_hz = 5.0\n").unwrap();
    let path = path.to_string_lossy().into_owned();
    let out = run(
        "meshslam-agent",
        &["--config", &path, "--robot-id", "6", "--print-config"],
    )
    .await;
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("robot_id = 6"), "{text}");
    assert!(text.contains("scan_hz = 5.0"), "{text}");
    // What it prints is itself a valid config file.
    let printed = dir.path().join("printed.toml");
    std::fs::write(&printed, text.as_bytes()).unwrap();
    let printed = printed.to_string_lossy().into_owned();
    let again = run("meshslam-agent", &["--config", &printed, "--print-config"]).await;
    assert_eq!(again.status.code(), Some(0));
    assert_eq!(String::from_utf8_lossy(&again.stdout), text);

    let relay = run("meshslam-relay", &["--id", "3", "--print-config"]).await;
    assert_eq!(relay.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&relay.stdout).contains("relay_id = 3"));
}
