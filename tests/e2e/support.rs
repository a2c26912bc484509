//! Helpers: binaries, free ports, child processes that die with the test, test clients,
//! deadline polling.

use std::future::Future;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::time::{Duration, Instant};

use meshslam_agent::{AgentConfig, AgentStats, RunOptions};
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use tokio::process::{Child, Command};
use tokio::sync::oneshot;

/// Logs of the in-process nodes to stderr when `MESHSLAM_TEST_LOG` holds a filter (e.g.
/// `meshslam_agent=debug`): what to look at when an end-to-end test fails.
pub fn init_test_log() {
    if let Ok(filter) = std::env::var("MESHSLAM_TEST_LOG") {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::new(filter))
            .with_writer(std::io::stderr)
            .try_init();
    }
}

/// One process test at a time (see main.rs).
pub static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// One container test at a time, beside the process tests (see main.rs).
pub static CONTAINERS: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

pub const MISSION: &str = "e2e";

/// `target/<profile>/` of this test build, where `cargo build` put the binaries.
fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/e2e-<hash>
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile> above the test executable")
        .to_path_buf()
}

/// Path of a workspace binary; fails with the command to run when it was not built.
pub fn binary(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(
        path.is_file(),
        "{} is missing: the end-to-end tests spawn the real binaries. Run `bash scripts/test.sh`, \
         or `cargo build --locked -p meshslam-agent -p meshslam-relay` (same profile and \
         CARGO_TARGET_DIR as the tests) before `cargo test -p meshslam-tests`",
        path.display()
    );
    path
}

/// A TCP port that was free a moment ago on 127.0.0.1.
pub fn free_port() -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    listener.local_addr().expect("local addr").port()
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// A child process killed when dropped; its stderr goes to a file for later checks.
#[derive(Debug)]
pub struct Proc {
    pub child: Child,
    pub log: PathBuf,
    _dir: Arc<tempfile::TempDir>,
}

impl Proc {
    pub fn spawn(bin: &str, args: &[String], dir: &Arc<tempfile::TempDir>, log_name: &str) -> Self {
        let log = dir.path().join(log_name);
        let file = std::fs::File::create(&log).expect("create log file");
        let child = Command::new(binary(bin))
            .args(args)
            .env("RUST_LOG", "info,zenoh=warn")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(file)
            .kill_on_drop(true)
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {bin}: {e}"));
        Self {
            child,
            log,
            _dir: dir.clone(),
        }
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// SIGKILL and reap.
    pub async fn kill(&mut self) {
        self.child.kill().await.expect("kill child");
    }

    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }
}

/// Starts a relay process listening on `port` (dialling nobody).
pub fn spawn_relay(id: u16, port: u16, dir: &Arc<tempfile::TempDir>) -> Proc {
    spawn_relay_with_lease(id, port, dir, 1000)
}

/// [`spawn_relay`] with a Zenoh lease of `lease_ms`.
pub fn spawn_relay_with_lease(
    id: u16,
    port: u16,
    dir: &Arc<tempfile::TempDir>,
    lease_ms: u64,
) -> Proc {
    let args = vec![
        "--id".to_owned(),
        id.to_string(),
        "--mission".to_owned(),
        MISSION.to_owned(),
        "--listen".to_owned(),
        endpoint(port),
        "--lease-ms".to_owned(),
        lease_ms.to_string(),
    ];
    Proc::spawn(
        "meshslam-relay",
        &args,
        dir,
        &format!("relay-{id}-{port}.log"),
    )
}

/// Agent config for in-process agents: fast rates, short lease, given endpoints.
pub fn agent_config(robot_id: u16, listen: Vec<String>, connect: Vec<String>) -> AgentConfig {
    let mut c = AgentConfig {
        robot_id,
        mission: MISSION.to_owned(),
        ..AgentConfig::default()
    };
    c.mesh = MeshConfig {
        listen,
        connect,
        connect_timeout_ms: 5_000,
        lease_ms: 1_000,
        ..MeshConfig::default()
    };
    c
}

/// An agent running in this process (its own Zenoh session, real sockets).
#[derive(Debug)]
pub struct InProcAgent {
    pub stats: Arc<AgentStats>,
    stop: Option<oneshot::Sender<()>>,
    task:
        tokio::task::JoinHandle<Result<meshslam_agent::StatsSnapshot, meshslam_agent::AgentError>>,
}

impl InProcAgent {
    pub fn start(config: AgentConfig) -> Self {
        let stats = Arc::new(AgentStats::default());
        let options = RunOptions {
            stats: stats.clone(),
            ..RunOptions::default()
        };
        let (stop, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(meshslam_agent::run(config, options, async move {
            let _ = rx.await;
        }));
        Self {
            stats,
            stop: Some(stop),
            task,
        }
    }

    pub async fn wait_ready(&self, within: Duration) {
        let stats = self.stats.clone();
        wait_for("agent ready", within, || {
            let s = stats.clone();
            async move { s.snapshot().ready }
        })
        .await;
    }

    pub async fn stop(mut self) -> meshslam_agent::StatsSnapshot {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        tokio::time::timeout(Duration::from_secs(10), &mut self.task)
            .await
            .expect("agent stops within 10 s")
            .expect("agent task")
            .expect("agent ran cleanly")
    }
}

/// A Zenoh client session connected to `port` (observers, rogue publishers).
pub async fn client(port: u16) -> zenoh::Session {
    let mesh = MeshConfig {
        connect: vec![endpoint(port)],
        connect_timeout_ms: 5_000,
        ..MeshConfig::default()
    };
    open_session(&mesh, MeshMode::Client, "test-client")
        .await
        .expect("test client connects")
}

/// Polls `check` every 20 ms until it is true; panics with `what` after `within`.
/// Returns the time it took.
pub async fn wait_for<F, Fut>(what: &str, within: Duration, mut check: F) -> Duration
where
    F: FnMut() -> Fut,
    Fut: Future<Output = bool>,
{
    let start = Instant::now();
    loop {
        if check().await {
            return start.elapsed();
        }
        assert!(
            start.elapsed() < within,
            "timed out after {within:?} waiting for: {what}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Waits until something listens on `port` (a relay process coming up).
pub async fn wait_listening(port: u16, within: Duration) {
    wait_for(
        &format!("a listener on 127.0.0.1:{port}"),
        within,
        || async move {
            tokio::net::TcpStream::connect(("127.0.0.1", port))
                .await
                .is_ok()
        },
    )
    .await;
}

pub fn tempdir() -> Arc<tempfile::TempDir> {
    Arc::new(tempfile::tempdir().expect("tempdir"))
}

/// Waits until `session` knows a subscriber (not its own) matching `key`: the routers
/// between here and there have propagated the subscription.
pub async fn wait_subscribed(session: &zenoh::Session, key: &str, within: Duration) -> Duration {
    let publisher = session
        .declare_publisher(key.to_owned())
        .await
        .expect("declare publisher");
    let p = &publisher;
    wait_for(
        &format!("a subscriber matching {key}"),
        within,
        || async move { p.matching_status().await.is_ok_and(|s| s.matching()) },
    )
    .await
}

// ---------------------------------------------------------------- secure mode

/// `tls/127.0.0.1:<port>` (TLS runs over TCP, so [`free_port`] picks its ports too).
pub fn tls_endpoint(port: u16) -> String {
    format!("tls/127.0.0.1:{port}")
}

/// A mission PKI in a temp dir, made with the real `meshslam-relay pki` command.
#[derive(Debug)]
pub struct TestPki {
    pub dir: Arc<tempfile::TempDir>,
}

impl TestPki {
    /// `meshslam-relay pki init --out <dir>/<name>`.
    pub fn new(dir: &Arc<tempfile::TempDir>, name: &str) -> Self {
        let pki = Self { dir: dir.clone() };
        pki.run(&["init", "--out", &pki.ca_dir(name).to_string_lossy()]);
        pki
    }

    fn ca_dir(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn run(&self, args: &[&str]) {
        let out = std::process::Command::new(binary("meshslam-relay"))
            .arg("pki")
            .args(args)
            .output()
            .expect("run meshslam-relay pki");
        assert!(
            out.status.success(),
            "meshslam-relay pki {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    /// `pki issue --<kind> <who>` with the CA `name`; returns the node's `[mesh.tls]`.
    pub fn issue(&self, name: &str, kind: &str, who: &str) -> meshslam_relay::mesh::TlsConfig {
        let ca = self.ca_dir(name);
        let out = ca.join("nodes");
        let cn = if kind == "console" {
            format!("console-{who}")
        } else {
            format!("{kind}-{who}")
        };
        if !out.join(format!("{cn}.crt")).exists() {
            self.run(&[
                "issue",
                &format!("--{kind}"),
                who,
                "--ca",
                &ca.to_string_lossy(),
                "--out",
                &out.to_string_lossy(),
            ]);
        }
        meshslam_relay::mesh::TlsConfig {
            ca: ca.join("ca.crt"),
            cert: out.join(format!("{cn}.crt")),
            key: out.join(format!("{cn}.key")),
            verify_name_on_connect: false,
        }
    }
}

/// Mesh settings of a secure node: `tls`, given endpoints, short lease.
pub fn secure_mesh(
    tls: meshslam_relay::mesh::TlsConfig,
    listen: Vec<String>,
    connect: Vec<String>,
) -> MeshConfig {
    MeshConfig {
        listen,
        connect,
        connect_timeout_ms: 5_000,
        lease_ms: 1_000,
        tls: Some(tls),
        ..MeshConfig::default()
    }
}

/// The `--tls-*` flags of a binary for `tls`.
pub fn tls_args(tls: &meshslam_relay::mesh::TlsConfig) -> Vec<String> {
    vec![
        "--tls-ca".to_owned(),
        tls.ca.to_string_lossy().into_owned(),
        "--tls-cert".to_owned(),
        tls.cert.to_string_lossy().into_owned(),
        "--tls-key".to_owned(),
        tls.key.to_string_lossy().into_owned(),
    ]
}

/// Starts a secure relay process listening on `tls/127.0.0.1:<port>`.
pub fn spawn_secure_relay(
    id: u16,
    port: u16,
    dir: &Arc<tempfile::TempDir>,
    tls: &meshslam_relay::mesh::TlsConfig,
) -> Proc {
    spawn_secure_relay_with(id, port, dir, tls, &[])
}

/// [`spawn_secure_relay`] with `extra` arguments first (e.g. `--config FILE`).
pub fn spawn_secure_relay_with(
    id: u16,
    port: u16,
    dir: &Arc<tempfile::TempDir>,
    tls: &meshslam_relay::mesh::TlsConfig,
    extra: &[String],
) -> Proc {
    let mut args = extra.to_vec();
    args.extend([
        "--id".to_owned(),
        id.to_string(),
        "--mission".to_owned(),
        MISSION.to_owned(),
        "--listen".to_owned(),
        tls_endpoint(port),
        "--lease-ms".to_owned(),
        "1000".to_owned(),
    ]);
    args.extend(tls_args(tls));
    Proc::spawn(
        "meshslam-relay",
        &args,
        dir,
        &format!("relay-{id}-{port}.log"),
    )
}

/// A secure Zenoh session in `mode` dialling `tls/127.0.0.1:<port>` with `tls`.
pub async fn secure_session(
    tls: meshslam_relay::mesh::TlsConfig,
    port: u16,
    mode: MeshMode,
    region: &str,
) -> Result<zenoh::Session, meshslam_relay::RunError> {
    let mesh = secure_mesh(tls, vec![], vec![tls_endpoint(port)]);
    open_session(&mesh, mode, region).await
}
