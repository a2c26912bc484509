//! Issue 7: the mission as real containers (deploy/docker-compose.yml), their links cut,
//! degraded and healed from the host.
//!
//! Each test builds the images once per test run from the binaries this very test build
//! put next to the test executable (`deploy/build-images.sh --bin-dir`, no cargo run, no
//! registry), brings up its own compose project (unique name, console on a free host
//! port), watches the mission through the console's `GET /api/state`, and takes the
//! project down with `docker-compose down -v` in a drop guard (also when the test fails;
//! then it prints the containers' last log lines first).
//!
//! Docker missing: with `CI=true` the tests fail with the reason; otherwise they print
//! `SKIPPED` with it. Impairment is applied from the host inside the container's network
//! namespace (linked into /var/run/netns) with the simulator's kernel backends: netem
//! where the kernel has it, else nftables drop + tbf (`meshslam_sim::impair::probe`).
//!
//! The digest-agreement tests (issue tests 1, 2, 5, 6 and the "nothing lost" half of 3)
//! read the console's map fields and every robot's reported map version. Tests 1-5 and the
//! connectivity checks are scenarios of one test, `compose_scenarios` (run one alone with
//! `MESHSLAM_COMPOSE_SCENARIO=name`), so they take one test thread beside the process
//! tests. Test 6 (a 10-minute random schedule) is `#[ignore]`d: it alone would take a
//! quarter of CI's time budget; run it with `--ignored`.

use std::collections::BTreeMap;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::process::Stdio;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use meshslam_sim::impair::follow::compose::link_netns;
use meshslam_sim::impair::{
    BackendKind, Impairment, LinkImpairment, NetemBackend, NftTbfBackend, NodeInterface, Target,
    probe,
};
use serde_json::Value;
use tokio::process::Command;

use crate::support::{CONTAINERS, binary, free_port};

mod radio;
mod submaps;

/// Image tag the tests build and run (the user's `dev` images stay untouched).
const TAG: &str = "e2e";
/// Containers of the compose mission: 2 relays, 3 agents, the console, the simulator.
const SERVICES: usize = 7;
/// A robot is "fresh" at the console when it was heard within this.
const FRESH_NS: u64 = 1_000_000_000;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

fn compose_file() -> PathBuf {
    workspace_root().join("deploy/docker-compose.yml")
}

/// Runs `program args` with a timeout; Ok(stdout) or Err(what went wrong, with stderr).
async fn run(
    program: &str,
    args: &[&str],
    env: &[(&str, String)],
    within: Duration,
) -> Result<String, String> {
    let mut cmd = Command::new(program);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let line = format!("{program} {}", args.join(" "));
    let child = cmd
        .spawn()
        .map_err(|e| format!("`{line}` could not start: {e}"))?;
    match tokio::time::timeout(within, child.wait_with_output()).await {
        Err(_) => Err(format!("`{line}` took longer than {within:?}")),
        Ok(Err(e)) => Err(format!("`{line}`: {e}")),
        Ok(Ok(out)) if out.status.success() => {
            Ok(String::from_utf8_lossy(&out.stdout).into_owned())
        }
        Ok(Ok(out)) => Err(format!(
            "`{line}` failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )),
    }
}

/// Whether Docker and docker-compose answer; the reason when they do not.
async fn docker_missing() -> Option<String> {
    let short = Duration::from_secs(20);
    if let Err(e) = run(
        "docker",
        &["info", "--format", "{{.ServerVersion}}"],
        &[],
        short,
    )
    .await
    {
        return Some(format!("Docker is not usable: {e}"));
    }
    if let Err(e) = run("docker-compose", &["version", "--short"], &[], short).await {
        return Some(format!("docker-compose is not usable: {e}"));
    }
    None
}

/// `true` when the test may go on; prints SKIPPED (or fails when CI=true) otherwise.
async fn docker_or_skip(test: &str) -> bool {
    match docker_missing().await {
        None => true,
        Some(why) if std::env::var("CI").is_ok_and(|v| v == "true") => {
            panic!("{test}: CI=true but the container tests cannot run: {why}")
        }
        Some(why) => {
            eprintln!("SKIPPED {test}: {why}");
            false
        }
    }
}

/// The images, built once per test run from this build's binaries.
static IMAGES: tokio::sync::OnceCell<Duration> = tokio::sync::OnceCell::const_new();

async fn images() -> Duration {
    *IMAGES
        .get_or_init(|| async {
            let start = Instant::now();
            let bin_dir = binary("meshslam-agent")
                .parent()
                .expect("binary directory")
                .to_path_buf();
            for bin in [
                "meshslam-relay",
                "meshslam-console",
                "meshslam-sim",
                "meshslam-health",
            ] {
                binary(bin);
            }
            let script = workspace_root().join("deploy/build-images.sh");
            let out = run(
                "bash",
                &[
                    script.to_str().expect("utf-8 path"),
                    "--bin-dir",
                    bin_dir.to_str().expect("utf-8 path"),
                    "--tag",
                    TAG,
                ],
                &[],
                Duration::from_secs(300),
            )
            .await
            .unwrap_or_else(|e| panic!("building the images: {e}"));
            let took = start.elapsed();
            eprintln!("compose: images ready in {took:.1?}:\n{}", out.trim_end());
            took
        })
        .await
}

static PROJECT_COUNTER: AtomicU32 = AtomicU32::new(0);

/// One compose project: the mission's containers, networks and volumes, removed on drop.
#[derive(Debug)]
struct Mission {
    project: String,
    console_port: u16,
    http: reqwest::Client,
    netns: Vec<PathBuf>,
}

impl Mission {
    fn env(&self) -> Vec<(&'static str, String)> {
        vec![
            ("MESHSLAM_TAG", TAG.to_owned()),
            ("MESHSLAM_CONSOLE_PORT", self.console_port.to_string()),
            ("MESHSLAM_LOG", "info,zenoh=warn".to_owned()),
        ]
    }

    fn base_args(&self) -> Vec<String> {
        vec![
            "-p".to_owned(),
            self.project.clone(),
            "-f".to_owned(),
            compose_file().to_string_lossy().into_owned(),
        ]
    }

    async fn compose(&self, args: &[&str], within: Duration) -> String {
        let mut all = self.base_args();
        all.extend(args.iter().map(|s| (*s).to_owned()));
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        run("docker-compose", &refs, &self.env(), within)
            .await
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Images, `up -d` (which waits for the relays' healthchecks), then every container
    /// healthy and every robot and relay seen by the console.
    async fn up(test: &str) -> Self {
        let image_time = images().await;
        let n = PROJECT_COUNTER.fetch_add(1, Ordering::Relaxed);
        let mission = Self {
            project: format!("meshslam-e2e-{}-{n}", std::process::id()),
            console_port: free_port(),
            http: reqwest::Client::builder()
                .timeout(Duration::from_secs(2))
                .build()
                .expect("http client"),
            netns: Vec::new(),
        };
        let start = Instant::now();
        mission
            .compose(&["up", "-d", "--no-color"], Duration::from_secs(180))
            .await;
        let up = start.elapsed();
        let healthy = mission.wait_healthy(Duration::from_secs(60)).await;
        let seen = mission
            .wait_state(
                "every robot and relay seen by the console",
                Duration::from_secs(60),
                |s| {
                    [1, 2, 3].iter().all(|id| robot_fresh(s, *id))
                        && [1, 2].iter().all(|id| relay_alive(s, *id))
                },
            )
            .await;
        eprintln!(
            "{test}: images {image_time:.1?} (once per run), `up -d` {up:.1?}, all healthy after \
             {healthy:.1?}, console saw robots 1-3 and relays 1-2 {seen:.1?} later \
             (total {:.1?})",
            start.elapsed()
        );
        mission
    }

    async fn container(&self, service: &str) -> String {
        let id = self
            .compose(&["ps", "-q", service], Duration::from_secs(30))
            .await;
        let id = id.trim().to_owned();
        assert!(!id.is_empty(), "no container for service {service}");
        id
    }

    async fn inspect(&self, service: &str, format: &str) -> String {
        let id = self.container(service).await;
        run(
            "docker",
            &["inspect", "-f", format, &id],
            &[],
            Duration::from_secs(30),
        )
        .await
        .unwrap_or_else(|e| panic!("{e}"))
        .trim()
        .to_owned()
    }

    /// Waits until every running container's healthcheck says healthy.
    async fn wait_healthy(&self, within: Duration) -> Duration {
        let start = Instant::now();
        loop {
            let ids = self.compose(&["ps", "-q"], Duration::from_secs(30)).await;
            let ids: Vec<&str> = ids.split_whitespace().collect();
            let mut args = vec!["inspect", "-f", "{{.Name}} {{.State.Health.Status}}"];
            args.extend(ids.iter().copied());
            let states = run("docker", &args, &[], Duration::from_secs(30))
                .await
                .unwrap_or_else(|e| panic!("{e}"));
            if ids.len() == SERVICES && states.lines().all(|l| l.ends_with(" healthy")) {
                return start.elapsed();
            }
            assert!(
                start.elapsed() < within,
                "timed out after {within:?} waiting for {SERVICES} healthy containers: {states}"
            );
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    }

    /// The console's full snapshot, or None when it does not answer.
    async fn state(&self) -> Option<Value> {
        let url = format!("http://127.0.0.1:{}/api/state", self.console_port);
        let response = self.http.get(url).send().await.ok()?;
        if !response.status().is_success() {
            return None;
        }
        response.json::<Value>().await.ok()
    }

    /// Retries `state` until it answers or `within` has passed.
    async fn state_within(&self, within: Duration) -> Option<Value> {
        let start = Instant::now();
        loop {
            if let Some(s) = self.state().await {
                return Some(s);
            }
            if start.elapsed() >= within {
                return None;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    /// Polls the console every 100 ms until `check` holds; panics after `within` with
    /// the last snapshot. Returns the time it took.
    async fn wait_state(
        &self,
        what: &str,
        within: Duration,
        mut check: impl FnMut(&Value) -> bool,
    ) -> Duration {
        let start = Instant::now();
        let mut last = None;
        loop {
            if let Some(s) = self.state().await {
                if check(&s) {
                    return start.elapsed();
                }
                last = Some(s);
            }
            if start.elapsed() >= within {
                panic!(
                    "timed out after {within:?} waiting for: {what}; last console state: {}",
                    last.map_or("none (console did not answer)".to_owned(), |s| summary(&s))
                );
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// The IPv4 address of `service` on the mission's `mesh` network.
    async fn mesh_ip(&self, service: &str) -> String {
        let nets = self
            .inspect(
                service,
                "{{range $k, $v := .NetworkSettings.Networks}}{{$k}} {{$v.IPAddress}}\n{{end}}",
            )
            .await;
        nets.lines()
            .find_map(|l| {
                let (net, ip) = l.split_once(' ')?;
                net.ends_with("_mesh").then(|| ip.trim().to_owned())
            })
            .unwrap_or_else(|| panic!("{service} is not on the mesh network: {nets}"))
    }

    /// Links `service`'s network namespace into /var/run/netns (removed on drop) and finds
    /// its mesh interface there.
    async fn mesh_interface(&mut self, service: &str) -> NodeInterface {
        let pid: u32 = self
            .inspect(service, "{{.State.Pid}}")
            .await
            .trim()
            .parse()
            .unwrap_or_else(|e| panic!("{service}'s pid: {e}"));
        let name = format!("{}-{service}", self.project);
        let ip: std::net::Ipv4Addr = self
            .mesh_ip(service)
            .await
            .parse()
            .unwrap_or_else(|e| panic!("{service}'s mesh address: {e}"));
        self.netns.push(PathBuf::from("/var/run/netns").join(&name));
        let link_name = name.clone();
        tokio::task::spawn_blocking(move || link_netns(&link_name, pid, ip))
            .await
            .expect("the netns link task")
            .unwrap_or_else(|e| panic!("{service}: {e:#}"))
    }

    /// The peer addresses of `service`'s established TCP connections to port 7447.
    async fn router_peers(&self, iface: &NodeInterface) -> Vec<String> {
        let ns = iface.netns.as_deref().expect("a netns");
        let out = run(
            "ip",
            &["netns", "exec", ns, "ss", "-Htn", "state", "established"],
            &[],
            Duration::from_secs(10),
        )
        .await
        .unwrap_or_else(|e| panic!("{e}"));
        out.lines()
            .filter_map(|l| l.split_whitespace().last())
            .filter_map(|peer| peer.strip_suffix(":7447").map(str::to_owned))
            .collect()
    }
}

impl Drop for Mission {
    fn drop(&mut self) {
        for link in &self.netns {
            let _ = std::fs::remove_file(link);
        }
        let compose = |args: &[&str]| {
            let mut cmd = std::process::Command::new("docker-compose");
            cmd.args(self.base_args()).args(args).stdin(Stdio::null());
            for (k, v) in self.env() {
                cmd.env(k, v);
            }
            cmd
        };
        if std::thread::panicking() {
            let _ = run_blocking(
                compose(&["logs", "--no-color", "--tail", "40"]),
                Duration::from_secs(30),
            );
        }
        let mut down = compose(&["down", "-v", "--remove-orphans", "-t", "2"]);
        down.stdout(Stdio::null()).stderr(Stdio::null());
        if let Err(e) = run_blocking(down, Duration::from_secs(120)) {
            eprintln!(
                "compose: `down -v` of {} failed: {e}; remove it by hand",
                self.project
            );
        }
    }
}

/// Runs a std command to completion within `within` (killed after it).
fn run_blocking(mut cmd: std::process::Command, within: Duration) -> Result<(), String> {
    let mut child = cmd.spawn().map_err(|e| e.to_string())?;
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(status)) if status.success() => return Ok(()),
            Ok(Some(status)) => return Err(format!("exit {status}")),
            Ok(None) if start.elapsed() > within => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!("took longer than {within:?}"));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(100)),
            Err(e) => return Err(e.to_string()),
        }
    }
}

fn robots(s: &Value) -> impl Iterator<Item = &Value> {
    s["robots"].as_array().into_iter().flatten()
}

fn robot(s: &Value, id: u64) -> Option<&Value> {
    robots(s).find(|r| r["id"].as_u64() == Some(id))
}

fn now_ns(s: &Value) -> u64 {
    s["now_ns"].as_u64().unwrap_or(0)
}

fn last_seen_ns(s: &Value, id: u64) -> u64 {
    robot(s, id)
        .and_then(|r| r["last_seen_ns"].as_u64())
        .unwrap_or(0)
}

/// Heard within [`FRESH_NS`], alive, with a pose.
fn robot_fresh(s: &Value, id: u64) -> bool {
    robot(s, id).is_some_and(|r| {
        r["alive"].as_bool() == Some(true)
            && !r["pose"].is_null()
            && now_ns(s).saturating_sub(r["last_seen_ns"].as_u64().unwrap_or(0)) < FRESH_NS
    })
}

fn relay_alive(s: &Value, id: u64) -> bool {
    s["relays"]
        .as_array()
        .into_iter()
        .flatten()
        .any(|r| r["id"].as_u64() == Some(id) && r["alive"].as_bool() == Some(true))
}

fn summary(s: &Value) -> String {
    let now = now_ns(s);
    let robots: Vec<String> = robots(s)
        .map(|r| {
            format!(
                "robot {} alive={} lost={} heard {:.1} s ago map_version={}",
                r["id"],
                r["alive"],
                r["lost"],
                now.saturating_sub(r["last_seen_ns"].as_u64().unwrap_or(0)) as f64 / 1e9,
                r["map_version"]
            )
        })
        .collect();
    let relays: Vec<String> = s["relays"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|r| format!("relay {} alive={}", r["id"], r["alive"]))
        .collect();
    format!(
        "[{}] [{}] master={} map={}",
        robots.join("; "),
        relays.join("; "),
        s["master"],
        s["map"]
    )
}

/// The kernel backend for the containers' mesh interfaces; None (after printing why, or
/// failing when CI=true) when this host has none.
fn kernel_backend(
    test: &str,
    nodes: BTreeMap<String, NodeInterface>,
) -> Option<Box<dyn Impairment>> {
    let host = probe();
    match host.best_kernel_backend() {
        Some(BackendKind::Netem) => {
            eprintln!(
                "{test}: impairment backend: netem (tc qdisc netem in the container's netns)"
            );
            Some(Box::new(NetemBackend::new(nodes)))
        }
        Some(BackendKind::NftTbf) => {
            eprintln!(
                "{test}: impairment backend: nftables drop + tbf (no netem here: {})",
                host.netem
            );
            Some(Box::new(NftTbfBackend::new(nodes)))
        }
        _ => {
            let why = format!("no kernel impairment backend on this host:\n{host}");
            if std::env::var("CI").is_ok_and(|v| v == "true") {
                panic!("{test}: CI=true but {why}");
            }
            eprintln!("SKIPPED {test}: {why}");
            None
        }
    }
}

/// Runs a blocking impairment call off the async threads.
async fn impair(backend: &dyn Impairment, node: &str, imp: LinkImpairment) {
    // The kernel backends run tc/nft (a few ms); block_in_place keeps the runtime serving.
    tokio::task::block_in_place(|| backend.apply(&Target::node(node), &imp))
        .unwrap_or_else(|e| panic!("impair {node}: {e}"));
}

/// Packets the nftables table of `iface` dropped so far (nft+tbf backend), if any.
async fn nft_dropped(iface: &NodeInterface) -> Option<u64> {
    let ns = iface.netns.as_deref()?;
    let clean: String = iface
        .dev
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let table = format!("meshslam_impair_{clean}");
    let out = run(
        "ip",
        &["netns", "exec", ns, "nft", "list", "table", "inet", &table],
        &[],
        Duration::from_secs(10),
    )
    .await
    .ok()?;
    let mut total = 0;
    for word in out.split("packets ").skip(1) {
        total += word.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total)
}

/// Samples robot `id`'s last-seen stamp every 50 ms for `window`: (updates seen, longest
/// gap between updates).
async fn update_stats(m: &Mission, id: u64, window: Duration) -> (u32, Duration) {
    let start = Instant::now();
    let mut updates = 0;
    let mut last = 0;
    let mut last_change = Instant::now();
    let mut max_gap = Duration::ZERO;
    while start.elapsed() < window {
        if let Some(s) = m.state().await {
            let seen = last_seen_ns(&s, id);
            if seen != last {
                if last != 0 {
                    updates += 1;
                    max_gap = max_gap.max(last_change.elapsed());
                }
                last = seen;
                last_change = Instant::now();
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    (updates, max_gap.max(last_change.elapsed()))
}

/// A container scenario: its name and how to start it.
type Scenario = (
    &'static str,
    fn() -> Pin<Box<dyn Future<Output = ()> + Send>>,
);

/// Every container scenario (issue tests 1-5 and the connectivity checks), one after
/// another in one test. As one test it runs on one of libtest's threads while the process
/// tests run on the other; as eight tests they took both threads and the process tests
/// queued behind them. Each scenario runs in its own task: a failing one is reported
/// (with its containers' logs, by its drop guard) and the others still run.
/// `MESHSLAM_COMPOSE_SCENARIO=SUBSTRING` runs only the scenarios whose name contains it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn compose_scenarios() {
    let _lane = CONTAINERS.lock().await;
    if !docker_or_skip("compose_scenarios").await {
        return;
    }
    // `stringify!` keeps each name the function's own.
    macro_rules! scenario {
        ($f:ident) => {
            (stringify!($f), || Box::pin($f()))
        };
    }
    let scenarios: [Scenario; 9] = [
        scenario!(compose_mission_console_sees_every_robot),
        scenario!(compose_relay_killed_traffic_goes_through_the_other),
        scenario!(compose_agent_restart_with_volume_resumes),
        scenario!(compose_impairment_cuts_and_degrades_one_robot),
        ("compose_radio_model_drives_the_mesh_links", || {
            Box::pin(radio::compose_radio_model_drives_the_mesh_links())
        }),
        scenario!(compose_cut_robot_60s_then_digests_agree),
        scenario!(compose_master_killed_new_master_within_5s),
        scenario!(compose_agent_restart_loses_no_submap),
        scenario!(compose_20_percent_loss_everywhere_map_converges),
    ];
    let only = std::env::var("MESHSLAM_COMPOSE_SCENARIO").ok();
    let mut failed = Vec::new();
    for (name, scenario) in scenarios {
        if only.as_deref().is_some_and(|o| !name.contains(o)) {
            continue;
        }
        let started = Instant::now();
        match tokio::spawn(scenario()).await {
            Ok(()) => eprintln!("container scenario {name}: ok in {:.1?}", started.elapsed()),
            Err(err) => {
                eprintln!(
                    "container scenario {name}: FAILED after {:.1?}: {err}",
                    started.elapsed()
                );
                failed.push(name);
            }
        }
    }
    assert!(failed.is_empty(), "container scenarios failed: {failed:?}");
}

/// Mesh connectivity through the relays: all seven containers healthy, and the console (a
/// client of relay 1) sees every robot's status and pose and both relays.
async fn compose_mission_console_sees_every_robot() {
    let test = "compose_mission_console_sees_every_robot";
    if !docker_or_skip(test).await {
        return;
    }
    let m = Mission::up(test).await;
    // Keep watching for a few seconds: every robot stays fresh all along.
    let (updates, gap) = update_stats(&m, 3, Duration::from_secs(3)).await;
    let s = m.state().await.expect("console answers");
    for id in [1, 2, 3] {
        assert!(robot_fresh(&s, id), "robot {id} not fresh: {}", summary(&s));
    }
    assert!(
        robot(&s, 3).is_some_and(|r| r["carries_relay"].as_bool() == Some(true)),
        "robot 3 carries a relay: {}",
        summary(&s)
    );
    // The simulator drives the robots over the sensor bus: every robot moves, and their
    // statuses carry the radio links the simulator's radio model gives them.
    let start_pose = |s: &Value, id: u64| {
        robot(s, id).and_then(|r| {
            let p = r["pose"].as_array()?;
            Some((p.first()?.as_f64()?, p.get(1)?.as_f64()?))
        })
    };
    let first: Vec<Option<(f64, f64)>> = [1, 2, 3].iter().map(|id| start_pose(&s, *id)).collect();
    let moved = m
        .wait_state(
            "every robot driven by the simulator, radio links reported",
            Duration::from_secs(60),
            |s| {
                let all_moved = [1u64, 2, 3].iter().zip(&first).all(|(id, p0)| {
                    match (p0, start_pose(s, *id)) {
                        (Some((x0, y0)), Some((x, y))) => (x - x0).hypot(y - y0) > 0.3,
                        _ => false,
                    }
                });
                let robot_links = s["links"].as_array().is_some_and(|ls| {
                    ls.iter().any(|l| {
                        l["a"].as_str().is_some_and(|a| a.starts_with("robot-"))
                            && l["b"].as_str().is_some_and(|b| b.starts_with("robot-"))
                    })
                });
                all_moved && robot_links
            },
        )
        .await;
    eprintln!(
        "{test}: robot 3 status/pose updates at the console in 3 s: {updates}, longest gap {gap:.2?}; every robot moved 0.3 m and radio links shown {moved:.2?} later; {}",
        summary(&s)
    );
}

/// Issue test 4: kill the relay the console is attached to; the console moves to the other
/// relay and hears every robot again.
async fn compose_relay_killed_traffic_goes_through_the_other() {
    let test = "compose_relay_killed_traffic_goes_through_the_other (issue test 4)";
    if !docker_or_skip(test).await {
        return;
    }
    let mut m = Mission::up(test).await;
    let console = m.mesh_interface("console").await;
    let relay_1 = m.mesh_ip("relay-1").await;
    let relay_2 = m.mesh_ip("relay-2").await;
    let peers = m.router_peers(&console).await;
    assert_eq!(
        peers,
        vec![relay_1.clone()],
        "the console is a client of relay 1 first"
    );

    let killed_at = Instant::now();
    m.compose(&["kill", "relay-1"], Duration::from_secs(30))
        .await;
    let kill_stamp = m.state().await.map_or(0, |s| now_ns(&s));
    let relay_gone = m
        .wait_state(
            "relay 1 gone at the console",
            Duration::from_secs(20),
            |s| !relay_alive(s, 1),
        )
        .await;
    let back = m
        .wait_state(
            "every robot heard after the kill",
            Duration::from_secs(30),
            |s| {
                [1, 2, 3]
                    .iter()
                    .all(|id| last_seen_ns(s, *id) > kill_stamp && robot_fresh(s, *id))
                    && relay_alive(s, 2)
            },
        )
        .await;
    let failover = killed_at.elapsed();
    let peers = m.router_peers(&console).await;
    assert_eq!(
        peers,
        vec![relay_2.clone()],
        "the console is now a client of relay 2"
    );
    // And it stays so: every robot fresh for 3 s.
    for id in [1, 2, 3] {
        let (updates, gap) = update_stats(&m, id, Duration::from_secs(2)).await;
        assert!(
            updates > 0 && gap < Duration::from_secs(1),
            "robot {id} after failover: {updates} updates, gap {gap:?}"
        );
    }
    eprintln!(
        "{test}: relay 1 ({relay_1}) killed; console saw it gone {relay_gone:.2?} later; every robot heard \
         again through relay 2 ({relay_2}) {back:.2?} after that (failover {failover:.2?} after the kill)"
    );
}

/// Issue test 3 (the part today's agents can show): restart an agent container with its
/// store volume; it comes back on the mesh under the same id with the same volume.
async fn compose_agent_restart_with_volume_resumes() {
    let test = "compose_agent_restart_with_volume_resumes (issue test 3, part)";
    if !docker_or_skip(test).await {
        return;
    }
    let m = Mission::up(test).await;
    let mounts =
        "{{range .Mounts}}{{if eq .Destination \"/var/lib/meshslam\"}}{{.Name}}{{end}}{{end}}";
    let volume_before = m.inspect("agent-2", mounts).await;
    assert!(
        volume_before.ends_with("agent-2-store"),
        "agent-2's store volume: {volume_before:?}"
    );
    let container_before = m.container("agent-2").await;

    let stopped_at = Instant::now();
    m.compose(&["stop", "-t", "5", "agent-2"], Duration::from_secs(30))
        .await;
    let stop_took = stopped_at.elapsed();
    let lost = m
        .wait_state(
            "robot 2 gone at the console",
            Duration::from_secs(15),
            |s| {
                robot(s, 2).is_some_and(|r| {
                    r["alive"].as_bool() == Some(false) || r["lost"].as_bool() == Some(true)
                })
            },
        )
        .await;
    let stamp = m.state().await.map_or(0, |s| now_ns(&s));
    let started_at = Instant::now();
    m.compose(&["start", "agent-2"], Duration::from_secs(60))
        .await;
    let back = m
        .wait_state(
            "robot 2 back at the console",
            Duration::from_secs(30),
            |s| last_seen_ns(s, 2) > stamp && robot_fresh(s, 2),
        )
        .await;
    let resumed = started_at.elapsed();
    let volume_after = m.inspect("agent-2", mounts).await;
    assert_eq!(
        volume_after, volume_before,
        "the restarted agent has the same store volume"
    );
    assert_eq!(
        m.container("agent-2").await,
        container_before,
        "same container, restarted"
    );
    let s = m.state().await.expect("console answers");
    for id in [1, 3] {
        assert!(
            robot_fresh(&s, id),
            "robot {id} unaffected: {}",
            summary(&s)
        );
    }
    eprintln!(
        "{test}: `stop` took {stop_took:.2?}; console saw robot 2 gone {lost:.2?} after it; robot 2 heard again \
         {resumed:.2?} after `start` ({back:.2?} of polling); volume {volume_after} kept (the sub-maps \
         it holds: compose_agent_restart_loses_no_submap)"
    );
}

/// Kernel impairment on one container's mesh interface: a cut silences robot 1 at the
/// console while the others go on, a heal brings it back, 30 % loss degrades but does not
/// stop it.
async fn compose_impairment_cuts_and_degrades_one_robot() {
    let test = "compose_impairment_cuts_and_degrades_one_robot";
    if !docker_or_skip(test).await {
        return;
    }
    let mut m = Mission::up(test).await;
    let iface = m.mesh_interface("agent-1").await;
    let Some(backend) = kernel_backend(
        test,
        BTreeMap::from([("robot-1".to_owned(), iface.clone())]),
    ) else {
        return;
    };
    let (base_updates, base_gap) = update_stats(&m, 1, Duration::from_secs(4)).await;

    let cut_at = Instant::now();
    impair(
        backend.as_ref(),
        "robot-1",
        LinkImpairment {
            cut: true,
            ..LinkImpairment::NONE
        },
    )
    .await;
    let silent = m
        .wait_state(
            "robot 1 silent at the console after the cut",
            Duration::from_secs(10),
            |s| !robot_fresh(s, 1),
        )
        .await;
    let lost = m
        .wait_state(
            "robot 1 lost at the console",
            Duration::from_secs(15),
            |s| {
                robot(s, 1).is_some_and(|r| {
                    r["lost"].as_bool() == Some(true) || r["alive"].as_bool() == Some(false)
                })
            },
        )
        .await;
    // Stays silent while cut; the others are unaffected.
    let (cut_updates, _) = update_stats(&m, 1, Duration::from_secs(3)).await;
    assert_eq!(cut_updates, 0, "robot 1 heard through a cut link");
    let s = m.state().await.expect("console answers");
    for id in [2, 3] {
        assert!(
            robot_fresh(&s, id),
            "robot {id} is not cut: {}",
            summary(&s)
        );
    }
    let cut_dropped = nft_dropped(&iface).await;
    let cut_for = cut_at.elapsed();

    let stamp = m.state().await.map_or(0, |s| now_ns(&s));
    impair(backend.as_ref(), "robot-1", LinkImpairment::NONE).await;
    let back = m
        .wait_state(
            "robot 1 back after the heal",
            Duration::from_secs(30),
            |s| last_seen_ns(s, 1) > stamp && robot_fresh(s, 1),
        )
        .await;

    let loss = 0.3;
    impair(
        backend.as_ref(),
        "robot-1",
        LinkImpairment {
            loss,
            ..LinkImpairment::NONE
        },
    )
    .await;
    let before = nft_dropped(&iface).await;
    let (loss_updates, loss_gap) = update_stats(&m, 1, Duration::from_secs(6)).await;
    let after = nft_dropped(&iface).await;
    tokio::task::block_in_place(|| backend.clear(&Target::node("robot-1")))
        .unwrap_or_else(|e| panic!("clear: {e}"));
    assert!(loss_updates > 0, "robot 1 still heard under {loss} loss");
    if backend.kind() == BackendKind::NftTbf {
        let (b, a) = (before.expect("nft table"), after.expect("nft table"));
        assert!(
            a > b,
            "the nft drop rule dropped nothing under {loss} loss ({b} -> {a})"
        );
    }
    let s = m.state().await.expect("console answers");
    assert!(
        robot_fresh(&s, 1),
        "robot 1 after clearing: {}",
        summary(&s)
    );
    eprintln!(
        "{test}: {:?} on agent-1's {} ; baseline {base_updates} updates in 4 s (gap {base_gap:.2?}); \
         cut: silent at the console after {silent:.2?}, lost after {lost:.2?}, 0 updates in 3 s, \
         robots 2-3 fresh, dropped {cut_dropped:?} packets in {cut_for:.1?}; heal: heard again after {back:.2?}; \
         {:.0} % loss: {loss_updates} updates in 6 s, longest gap {loss_gap:.2?}, packets dropped {:?}",
        backend.kind(),
        iface.dev,
        loss * 100.0,
        before.zip(after).map(|(b, a)| a - b),
    );
}

// ---------------------------------------------------------------------------------------
// Global-map digest agreement (issue tests 1, 2, 5, 6 and the rest of 3). They need the
// agents to replicate sub-maps and agree on the global map version (issue 4).
// ---------------------------------------------------------------------------------------

/// The map version every robot reports and the console's (the master's) digest, when they
/// all agree: Some((version, digest)).
fn agreed_map(s: &Value) -> Option<(u64, String)> {
    let version = s["map"]["version"].as_u64()?;
    let digest = s["map"]["digest_hex"].as_str()?.to_owned();
    let all = [1, 2, 3]
        .iter()
        .all(|id| robot(s, *id).is_some_and(|r| r["map_version"].as_u64() == Some(version)));
    all.then_some((version, digest))
}

/// Waits for one agreed map at a version above `above`; returns it and the time it took.
async fn wait_agreement(
    m: &Mission,
    what: &str,
    above: u64,
    within: Duration,
) -> ((u64, String), Duration) {
    let mut agreed = None;
    let took = m
        .wait_state(what, within, |s| {
            agreed = agreed_map(s).filter(|(v, _)| *v > above);
            agreed.is_some()
        })
        .await;
    (agreed.expect("agreement seen"), took)
}

async fn cut_nodes(m: &mut Mission, services: &[&str]) -> Box<dyn Impairment> {
    let mut nodes = BTreeMap::new();
    for service in services {
        nodes.insert((*service).to_owned(), m.mesh_interface(service).await);
    }
    kernel_backend("compose digest test", nodes).expect("a kernel impairment backend")
}

/// Issue test 1: cut robot 3 off for 60 s while it maps, heal; one digest everywhere within
/// 10 s of the heal.
async fn compose_cut_robot_60s_then_digests_agree() {
    let test = "compose_cut_robot_60s_then_digests_agree (issue test 1)";
    if !docker_or_skip(test).await {
        return;
    }
    let mut m = Mission::up(test).await;
    let ((v0, _), _) = wait_agreement(&m, "a first agreed map", 0, Duration::from_secs(120)).await;
    let backend = cut_nodes(&mut m, &["agent-3"]).await;
    impair(
        backend.as_ref(),
        "agent-3",
        LinkImpairment {
            cut: true,
            ..LinkImpairment::NONE
        },
    )
    .await;
    tokio::time::sleep(Duration::from_secs(60)).await;
    impair(backend.as_ref(), "agent-3", LinkImpairment::NONE).await;
    let ((v, digest), took) =
        wait_agreement(&m, "one digest after the heal", v0, Duration::from_secs(10)).await;
    let (held, same_after) =
        submaps::wait_every_submap_everywhere(&m, Duration::from_secs(30)).await;
    eprintln!(
        "{test}: agreement on v{v} ({digest}) {took:.2?} after the heal (v{v0} before the cut); \
         every agent's store holds the same sub-maps, none missing in any robot's numbering, \
         {same_after:.2?} after that: per robot {held:?}"
    );
}

/// Issue test 2: kill the master's container; a new master within 5 s; the map goes on.
async fn compose_master_killed_new_master_within_5s() {
    let test = "compose_master_killed_new_master_within_5s (issue test 2)";
    if !docker_or_skip(test).await {
        return;
    }
    let m = Mission::up(test).await;
    let ((v0, _), _) = wait_agreement(&m, "a first agreed map", 0, Duration::from_secs(120)).await;
    let master = m
        .state()
        .await
        .and_then(|s| s["master"].as_u64())
        .expect("a master");
    let killed = Instant::now();
    m.compose(
        &["kill", &format!("agent-{master}")],
        Duration::from_secs(30),
    )
    .await;
    let elected = m
        .wait_state("a new master", Duration::from_secs(5), |s| {
            s["master"].as_u64().is_some_and(|id| id != master)
        })
        .await;
    let new_master = m.state().await.and_then(|s| s["master"].as_u64());
    let mut next = None;
    m.wait_state("the map continues", Duration::from_secs(60), |s| {
        next = s["map"]["version"].as_u64().filter(|v| *v > v0);
        next.is_some()
    })
    .await;
    eprintln!(
        "{test}: master {master} killed; robot {new_master:?} master {elected:.2?} later ({:.2?} after the kill); \
         map v{v0} -> v{next:?}",
        killed.elapsed()
    );
}

/// Issue test 3, the rest: after the restart every sub-map the robot had is there once.
async fn compose_agent_restart_loses_no_submap() {
    let test = "compose_agent_restart_loses_no_submap (issue test 3)";
    if !docker_or_skip(test).await {
        return;
    }
    let m = Mission::up(test).await;
    let ((v0, _), _) = wait_agreement(&m, "a first agreed map", 0, Duration::from_secs(120)).await;
    m.compose(&["restart", "-t", "5", "agent-2"], Duration::from_secs(60))
        .await;
    let ((v, digest), took) = wait_agreement(
        &m,
        "agreement after the restart",
        v0,
        Duration::from_secs(60),
    )
    .await;
    let (held, same_after) =
        submaps::wait_every_submap_everywhere(&m, Duration::from_secs(30)).await;
    eprintln!(
        "{test}: v{v0} before, v{v} ({digest}) agreed {took:.2?} after the restart; every store \
         holds the same sub-maps, no gap, none twice ({same_after:.2?} later): per robot {held:?}"
    );
}

/// Issue test 5: 20 % loss on every mesh link for 2 minutes; the mission goes on and the map
/// converges.
async fn compose_20_percent_loss_everywhere_map_converges() {
    let test = "compose_20_percent_loss_everywhere_map_converges (issue test 5)";
    if !docker_or_skip(test).await {
        return;
    }
    let mut m = Mission::up(test).await;
    let ((v0, _), _) = wait_agreement(&m, "a first agreed map", 0, Duration::from_secs(120)).await;
    let services = [
        "relay-1", "relay-2", "agent-1", "agent-2", "agent-3", "console",
    ];
    let backend = cut_nodes(&mut m, &services).await;
    for service in services {
        impair(
            backend.as_ref(),
            service,
            LinkImpairment {
                loss: 0.2,
                ..LinkImpairment::NONE
            },
        )
        .await;
    }
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(120) {
        // The console's published web port shares its impaired interface, so one GET
        // can lose its SYN or response more than once; retry inside a bounded window.
        let s = m
            .state_within(Duration::from_secs(10))
            .await
            .expect("console answers under loss within 10 s");
        for id in [1, 2, 3] {
            assert!(
                now_ns(&s).saturating_sub(last_seen_ns(&s, id)) < 5_000_000_000,
                "robot {id} silent for 5 s under 20 % loss: {}",
                summary(&s)
            );
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
    for service in services {
        impair(backend.as_ref(), service, LinkImpairment::NONE).await;
    }
    let ((v, digest), took) = wait_agreement(
        &m,
        "convergence after the loss",
        v0,
        Duration::from_secs(30),
    )
    .await;
    let (held, same_after) =
        submaps::wait_every_submap_everywhere(&m, Duration::from_secs(30)).await;
    eprintln!(
        "{test}: v{v0} -> v{v} ({digest}), agreed {took:.2?} after the loss ended; every store \
         holds the same sub-maps {same_after:.2?} later: per robot {held:?}"
    );
}

/// Issue test 6: a seeded random schedule of partitions and heals over 10 minutes; one
/// digest everywhere at the end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a 10-minute schedule: over the CI time budget; run with `--ignored`"]
async fn compose_random_partitions_10_min_one_digest() {
    let _serial = CONTAINERS.lock().await;
    let test = "compose_random_partitions_10_min_one_digest (issue test 6)";
    if !docker_or_skip(test).await {
        return;
    }
    let mut m = Mission::up(test).await;
    let ((v0, _), _) = wait_agreement(&m, "a first agreed map", 0, Duration::from_secs(120)).await;
    let services = ["agent-1", "agent-2", "agent-3", "relay-1", "relay-2"];
    let backend = cut_nodes(&mut m, &services).await;
    // xorshift64*, seed 7: the schedule is the same every run.
    let mut state: u64 = 7;
    let mut next = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        state.wrapping_mul(0x2545_f491_4f6c_dd1d)
    };
    let start = Instant::now();
    let mut events = 0;
    while start.elapsed() < Duration::from_secs(600) {
        let service = services[(next() % services.len() as u64) as usize];
        let cut = next() % 2 == 0;
        impair(
            backend.as_ref(),
            service,
            LinkImpairment {
                cut,
                ..LinkImpairment::NONE
            },
        )
        .await;
        events += 1;
        tokio::time::sleep(Duration::from_secs(5 + next() % 26)).await;
    }
    for service in services {
        impair(backend.as_ref(), service, LinkImpairment::NONE).await;
    }
    let ((v, digest), took) = wait_agreement(
        &m,
        "one digest after the schedule",
        v0,
        Duration::from_secs(60),
    )
    .await;
    // Up to 10 minutes of cuts leave a backlog of sub-maps that every robot's budget
    // (12 kB/s, a serial radio's) lets through at ~1 sub-map per second and producer.
    let (held, same_after) =
        submaps::wait_every_submap_everywhere(&m, Duration::from_secs(180)).await;
    eprintln!(
        "{test}: {events} cuts/heals in 10 min; v{v0} -> v{v} ({digest}) agreed {took:.2?} after the last heal; \
         every store holds the same sub-maps, no gap, none twice ({same_after:.2?} later): per robot {held:?}"
    );
}
