//! The real-time mission's agents when they run in this process (the default; with
//! `--external-agents` they are separate processes on the bus and none of this exists):
//! one `meshslam_agent::run` task per robot with its own mesh session, the mesh wired
//! through the userspace forwarder, and the console's session, which publishes the
//! console's map marks (the site's danger zones, `mission::marks`) as in lockstep.

use std::sync::Arc;
use std::time::Duration;

use meshslam_agent::clock::Clock;
use meshslam_agent::{AgentStats, NodeSlot, RunOptions};
use meshslam_wire::MissionId;
use tokio::sync::watch;
use tracing::warn;

use super::mesh::{ConsoleSession, MeshWiring};
use super::{AgentBusReport, RunningAgent, agent_config};
use crate::mission::MissionArgs;
use crate::mission::engine::Engine;
use crate::mission::marks::MarkPublisher;

/// See the module docs.
pub(super) struct InProcess {
    wiring: MeshWiring,
    console: ConsoleSession,
    agents: Vec<RunningAgent>,
    stats: Vec<Arc<AgentStats>>,
    stop_tx: watch::Sender<bool>,
    stopped_logged: bool,
}

impl InProcess {
    /// Wires the mesh (the robots and the console, the last radio node) and starts one
    /// agent per robot on the bus at `bus_endpoints`.
    pub(super) async fn start(
        engine: &mut Engine,
        args: &MissionArgs,
        bus_endpoints: &[String],
        mission: &MissionId,
        clock: &Arc<dyn Clock>,
    ) -> anyhow::Result<Self> {
        let n = engine.robots.len();
        let radio_names: Vec<String> = engine.net.nodes().iter().map(|n| n.name.clone()).collect();
        let mut wired: Vec<(String, usize)> = (0..n).map(|i| (radio_names[i].clone(), i)).collect();
        wired.push(("console-0".into(), radio_names.len() - 1));
        let wiring = MeshWiring::start(&wired, args.seed).await?;
        let console = ConsoleSession::open(&wiring.nodes[n], mission).await?;
        // The marks go under this mission's keys.
        engine.marks = MarkPublisher::new(mission.clone(), engine.marks.marks().to_vec());

        let (stop_tx, stop_rx) = watch::channel(false);
        let mut agents = Vec::with_capacity(n);
        let mut stats = Vec::with_capacity(n);
        for i in 0..n {
            let config = agent_config(engine, mission, i, bus_endpoints, &wiring.nodes[i]);
            let slot: NodeSlot = Arc::default();
            let agent_stats = Arc::new(AgentStats::default());
            let run_options = RunOptions {
                clock: clock.clone(),
                stats: agent_stats.clone(),
                camera: Some(engine.robots[i].camera_model),
                node_slot: Some(slot.clone()),
            };
            let mut rx = stop_rx.clone();
            let task = tokio::spawn(meshslam_agent::run(config, run_options, async move {
                let _ = rx.wait_for(|s| *s).await;
            }));
            stats.push(agent_stats);
            agents.push(RunningAgent {
                name: engine.robots[i].name.clone(),
                slot,
                task,
            });
        }
        Ok(Self {
            wiring,
            console,
            agents,
            stats,
            stop_tx,
            stopped_logged: false,
        })
    }

    /// The name of an agent that has stopped, if any.
    pub(super) fn stopped_agent(&self) -> Option<&str> {
        self.agents
            .iter()
            .find(|a| a.task.is_finished())
            .map(|a| a.name.as_str())
    }

    /// After a tick: the forwarder follows the radio model, the console publishes its
    /// marks when due, the console's inbox goes to the engine.
    pub(super) async fn tick(&mut self, engine: &mut Engine) -> anyhow::Result<()> {
        if let Some(links) = engine.net.links() {
            self.wiring.apply(links);
        }
        for o in engine.marks.due(engine.now_ns())? {
            self.console.publish(o).await;
        }
        while let Ok(bytes) = self.console.inbox.try_recv() {
            engine.console_receive(&bytes);
        }
        if !self.stopped_logged
            && let Some(name) = self.stopped_agent()
        {
            warn!(agent = name, "an agent stopped during the mission");
            self.stopped_logged = true;
        }
        Ok(())
    }

    /// Stops the agents (each within `stop_timeout`), hands their nodes back to the
    /// engine for the report and closes the mesh: bytes the forwarder carried, console
    /// messages dropped, and one report per agent.
    pub(super) async fn stop(
        mut self,
        engine: &mut Engine,
        stop_timeout: Duration,
    ) -> (u64, u64, Vec<AgentBusReport>) {
        let _ = self.stop_tx.send(true);
        let mut reports = Vec::with_capacity(self.agents.len());
        for (i, a) in self.agents.into_iter().enumerate() {
            let clean = match tokio::time::timeout(stop_timeout, a.task).await {
                Ok(Ok(Ok(_))) => true,
                Ok(Ok(Err(err))) => {
                    warn!(agent = a.name, %err, "agent failed");
                    false
                }
                Ok(Err(err)) => {
                    warn!(agent = a.name, %err, "agent task panicked");
                    false
                }
                Err(_) => {
                    warn!(agent = a.name, "agent did not stop in time");
                    false
                }
            };
            let node = a
                .slot
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .take();
            let handed_back = node.is_some();
            engine.robots[i].node = node;
            let s = self.stats[i].snapshot();
            reports.push(AgentBusReport {
                name: a.name,
                published_scans: s.published_scans,
                published_poses: s.published_poses,
                publish_errors: s.publish_errors,
                stopped_cleanly: clean && handed_back,
            });
        }
        while let Ok(bytes) = self.console.inbox.try_recv() {
            engine.console_receive(&bytes);
        }
        let forwarded = self.wiring.bytes_forwarded();
        let dropped = self
            .console
            .dropped
            .load(std::sync::atomic::Ordering::Relaxed);
        self.console.close().await;
        drop(self.wiring);
        (forwarded, dropped, reports)
    }
}
