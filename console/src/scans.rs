//! Raw scans on a thin link: the console subscribes to `robot/*/scan` only while someone
//! wants scans (a browser with the live view open, the Foxglove server, a recording), and
//! then at `scan_rate_hz`: each period it declares the subscription, keeps it until every
//! live robot delivered one scan (or a window ends), and undeclares it, so the robots'
//! scans cross the link to the console about once a period instead of at their full rate
//! (raw scans were most of the console's inbound traffic). At
//! [`CONTINUOUS_SCAN_HZ`](crate::config::CONTINUOUS_SCAN_HZ) or more, or while recording,
//! it stays subscribed.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use meshslam_relay::error::RunError;
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{MissionId, RobotId};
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

/// How the scan subscription is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum ScanPacing {
    Never,
    Continuous,
    /// One window per period.
    Sampled {
        period: Duration,
    },
}

impl ScanPacing {
    pub(crate) fn new(scan_rate_hz: f64, recording: bool) -> Self {
        if recording || scan_rate_hz >= CONTINUOUS_SCAN_HZ {
            ScanPacing::Continuous
        } else if scan_rate_hz > 0.0 {
            ScanPacing::Sampled {
                period: Duration::from_secs_f64(1.0 / scan_rate_hz),
            }
        } else {
            ScanPacing::Never
        }
    }
}

/// What one sampling window has seen.
#[derive(Debug, Default)]
struct Window {
    robots: Mutex<BTreeSet<u16>>,
    more: Notify,
}

/// Robots expected in a window: alive and not lost.
fn expected(state: &Mutex<MissionState>) -> BTreeSet<u16> {
    state.lock().map_or_else(
        |_| BTreeSet::new(),
        |s| {
            s.robots()
                .filter(|r| r.alive && !r.lost)
                .map(|r| r.id)
                .collect()
        },
    )
}

async fn declare(
    session: &Session,
    mission: &MissionId,
    tx: &mpsc::Sender<Inbound>,
    counters: &Arc<IngestCounters>,
    window: Option<&Arc<Window>>,
) -> Result<zenoh::pubsub::Subscriber<()>, RunError> {
    let tx = tx.clone();
    let counters = counters.clone();
    let window = window.cloned();
    session
        .declare_subscriber(keys::all_robots(mission, Topic::Scan))
        .callback(move |sample| {
            // One scan per robot a window: later ones (sent before the undeclare reached
            // the robot) crossed the link but are not passed on.
            let Some(window) = &window else {
                forward_sample(&sample, &tx, &counters, true);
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
                forward_sample(&sample, &tx, &counters, true);
            } else {
                count_sample(&sample, &counters, true);
            }
        })
        .await
        .map_err(|e| RunError::zenoh("declare scan subscriber", e))
}

/// Runs the scan subscription as [`ScanPacing`] and [`ScanDemand`] say until `stop`.
#[allow(clippy::too_many_arguments)]
pub(crate) async fn scan_task(
    session: Session,
    mission: MissionId,
    tx: mpsc::Sender<Inbound>,
    counters: Arc<IngestCounters>,
    state: Arc<Mutex<MissionState>>,
    demand: Arc<ScanDemand>,
    pacing: ScanPacing,
    mut stop: watch::Receiver<bool>,
) {
    let mut held: Option<zenoh::pubsub::Subscriber<()>> = None;
    loop {
        if *stop.borrow() {
            break;
        }
        let wanted = demand.wanted() && pacing != ScanPacing::Never;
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
            ScanPacing::Never => {}
            ScanPacing::Continuous => {
                if held.is_none() {
                    match declare(&session, &mission, &tx, &counters, None).await {
                        Ok(sub) => {
                            demand.windows.fetch_add(1, Ordering::Relaxed);
                            held = Some(sub);
                        }
                        Err(err) => warn!(%err, "cannot subscribe to scans; retrying"),
                    }
                }
                if wait_or_stop(&mut stop, IDLE_POLL).await {
                    break;
                }
            }
            ScanPacing::Sampled { period } => {
                let started = tokio::time::Instant::now();
                let window = Arc::new(Window::default());
                let want = expected(&state);
                match declare(&session, &mission, &tx, &counters, Some(&window)).await {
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
                    Err(err) => warn!(%err, "cannot subscribe to scans; retrying"),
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
        warn!(%err, "undeclaring the scan subscriber failed");
    }
}

/// Waits `d`; `true` when the console is stopping.
async fn wait_or_stop(stop: &mut watch::Receiver<bool>, d: Duration) -> bool {
    tokio::select! {
        _ = tokio::time::sleep(d) => *stop.borrow(),
        r = stop.changed() => r.is_err() || *stop.borrow(),
    }
}
