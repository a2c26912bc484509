//! Sampled subscriptions on a thin link: raw scans and poses are what robots send most
//! often, so the console takes them in windows instead of at the robots' full rate. Each
//! period (1/`scan_rate_hz` for scans, 1/`pose_rate_hz` for poses) it declares the
//! subscription, keeps it until every live robot delivered one sample (or the window, at
//! most half a period and at most 500 ms, ends), and undeclares it, so one sample per robot
//! crosses the link to the console about once a period. Scans are taken only while someone
//! wants them (a browser with the live view open, the Foxglove server, a recording; see
//! [`ScanDemand`]); poses always. At [`CONTINUOUS_SCAN_HZ`] or more, or while recording, the
//! subscription stays declared and gets every sample.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use meshslam_relay::error::RunError;
use meshslam_wire::RobotId;
use meshslam_wire::keys;
use tokio::sync::{Notify, mpsc, watch};
use tracing::warn;
use zenoh::Session;

use crate::config::CONTINUOUS_SCAN_HZ;
use crate::mesh::{Inbound, IngestCounters, count_sample, forward_sample};
use crate::state::MissionState;

/// Longest a sampling window stays open.
const MAX_WINDOW: Duration = Duration::from_millis(500);
/// How often demand is looked at while nobody wants scans.
const IDLE_POLL: Duration = Duration::from_millis(200);

/// Who wants scans now.
#[derive(Debug, Default)]
pub struct ScanDemand {
    viewers: AtomicUsize,
    /// The Foxglove server or a recording: always.
    always: bool,
    /// Subscription windows opened so far (for tests and the benchmark).
    pub windows: AtomicU64,
}

/// One viewer's claim on scans; dropping it gives it up.
#[derive(Debug)]
pub struct ViewerGuard(Arc<ScanDemand>);

impl Drop for ViewerGuard {
    fn drop(&mut self) {
        self.0.viewers.fetch_sub(1, Ordering::Relaxed);
    }
}

impl ScanDemand {
    pub fn new(always: bool) -> Self {
        Self {
            viewers: AtomicUsize::new(0),
            always,
            windows: AtomicU64::new(0),
        }
    }

    /// Registers a viewer (an open live view) until the guard drops.
    pub fn viewer(self: &Arc<Self>) -> ViewerGuard {
        self.viewers.fetch_add(1, Ordering::Relaxed);
        ViewerGuard(self.clone())
    }

    pub fn wanted(&self) -> bool {
        self.always || self.viewers.load(Ordering::Relaxed) > 0
    }
}

/// How a sampled subscription (scans or poses) is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SamplePacing {
    Never,
    Continuous,
    /// One window per period.
    Sampled {
        period: Duration,
    },
}

impl SamplePacing {
    pub(crate) fn new(rate_hz: f64, recording: bool) -> Self {
        if recording || rate_hz >= CONTINUOUS_SCAN_HZ {
            SamplePacing::Continuous
        } else if rate_hz > 0.0 {
            SamplePacing::Sampled {
                period: Duration::from_secs_f64(1.0 / rate_hz),
            }
        } else {
            SamplePacing::Never
        }
    }
}

/// What one sampling window has seen.
#[derive(Debug, Default)]
struct Window {
    robots: Mutex<BTreeSet<u16>>,
    more: Notify,
}

/// Robots expected in a window: every robot the console knows and has not judged lost
/// (heard within `ui.robot_lost_after_ms`, token not gone). Not only those whose liveliness
/// token arrived: on a saturated thin link the token can lag the data, and a window that
/// waits for nobody stays open its whole length, taking several samples per robot and
/// keeping the link saturated.
fn expected(state: &Mutex<MissionState>) -> BTreeSet<u16> {
    state.lock().map_or_else(
        |_| BTreeSet::new(),
        |s| s.robots().filter(|r| !r.lost).map(|r| r.id).collect(),
    )
}

/// What one sampled subscription takes.
#[derive(Debug, Clone)]
pub(crate) struct Sampled {
    /// Its key expression (every robot's scans, or poses).
    pub key: String,
    /// Counted as scan bytes in the ingest counters.
    pub is_scan: bool,
    pub pacing: SamplePacing,
}

async fn declare(
    session: &Session,
    what: &Sampled,
    tx: &mpsc::Sender<Inbound>,
    counters: &Arc<IngestCounters>,
    window: Option<&Arc<Window>>,
) -> Result<zenoh::pubsub::Subscriber<()>, RunError> {
    let tx = tx.clone();
    let counters = counters.clone();
    let window = window.cloned();
    let is_scan = what.is_scan;
    session
        .declare_subscriber(what.key.clone())
        .callback(move |sample| {
            // One sample per robot a window: later ones (sent before the undeclare reached
            // the robot) crossed the link but are not passed on.
            let Some(window) = &window else {
                forward_sample(&sample, &tx, &counters, is_scan);
                return;
            };
            let first = match keys::parse(sample.key_expr().as_str()) {
                Ok(keys::ParsedKey::Robot {
                    robot: RobotId(id), ..
                }) => window
                    .robots
                    .lock()
                    .map_or(true, |mut seen| seen.insert(id)),
                _ => true,
            };
            if first {
                window.more.notify_one();
                forward_sample(&sample, &tx, &counters, is_scan);
            } else {
                count_sample(&sample, &counters, is_scan);
            }
        })
        .await
        .map_err(|e| RunError::zenoh("declare sampled subscriber", e))
}

/// Runs one sampled subscription as its [`SamplePacing`] and `demand` say until `stop`.
pub(crate) async fn sampled_task(
    session: Session,
    what: Sampled,
    tx: mpsc::Sender<Inbound>,
    counters: Arc<IngestCounters>,
    state: Arc<Mutex<MissionState>>,
    demand: Arc<ScanDemand>,
    mut stop: watch::Receiver<bool>,
) {
    let pacing = what.pacing;
    let mut held: Option<zenoh::pubsub::Subscriber<()>> = None;
    loop {
        if *stop.borrow() {
            break;
        }
        let wanted = demand.wanted() && pacing != SamplePacing::Never;
        if !wanted {
            if let Some(sub) = held.take() {
                undeclare(sub).await;
            }
            if wait_or_stop(&mut stop, IDLE_POLL).await {
                break;
            }
            continue;
        }
        match pacing {
            SamplePacing::Never => {}
            SamplePacing::Continuous => {
                if held.is_none() {
                    match declare(&session, &what, &tx, &counters, None).await {
                        Ok(sub) => {
                            demand.windows.fetch_add(1, Ordering::Relaxed);
                            held = Some(sub);
                        }
                        Err(err) => warn!(%err, key = %what.key, "cannot subscribe; retrying"),
                    }
                }
                if wait_or_stop(&mut stop, IDLE_POLL).await {
                    break;
                }
            }
            SamplePacing::Sampled { period } => {
                let started = tokio::time::Instant::now();
                let window = Arc::new(Window::default());
                let want = expected(&state);
                match declare(&session, &what, &tx, &counters, Some(&window)).await {
                    Ok(sub) => {
                        demand.windows.fetch_add(1, Ordering::Relaxed);
                        let close_at = started + (period / 2).min(MAX_WINDOW);
                        loop {
                            let all = window
                                .robots
                                .lock()
                                .is_ok_and(|seen| !want.is_empty() && want.is_subset(&seen));
                            if all {
                                break;
                            }
                            tokio::select! {
                                _ = window.more.notified() => {}
                                _ = tokio::time::sleep_until(close_at) => break,
                                _ = stop.changed() => break,
                            }
                        }
                        undeclare(sub).await;
                    }
                    Err(err) => warn!(%err, key = %what.key, "cannot subscribe; retrying"),
                }
                let rest = period.saturating_sub(started.elapsed());
                if wait_or_stop(&mut stop, rest).await {
                    break;
                }
            }
        }
    }
    if let Some(sub) = held.take() {
        undeclare(sub).await;
    }
}

async fn undeclare(sub: zenoh::pubsub::Subscriber<()>) {
    if let Err(err) = sub.undeclare().await {
        warn!(%err, "undeclaring a sampled subscriber failed");
    }
}

/// Waits `d`; `true` when the console is stopping.
async fn wait_or_stop(stop: &mut watch::Receiver<bool>, d: Duration) -> bool {
    tokio::select! {
        _ = tokio::time::sleep(d) => *stop.borrow(),
        r = stop.changed() => r.is_err() || *stop.borrow(),
    }
}
