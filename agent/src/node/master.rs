//! The global map: built by the master, adopted by everyone else.
//!
//! While this node is master it feeds every held sub-map (the replicated wire form, so any
//! node would feed the same bytes) into a [`MapMerger`], with intra-robot constraints
//! between consecutive seqs of a robot only (a gap stays a gap until it is filled: the set
//! of constraints is a function of the set of sub-maps, not of arrival order). At most
//! every [`MasterOptions::update_period_ns`] it spends [`MasterOptions::max_matches`]
//! inter-robot matches (the CPU bound), applies the operator's decisions, and when the
//! digest changed renders the main component and publishes a [`GlobalMapSummary`] plus
//! the tiles whose content changed, at [`TrafficClass::Submap`]; the summary is repeated
//! every [`MasterOptions::summary_period_ns`] for late joiners. The inter-robot
//! constraints with their status go out as a [`ConstraintList`] on `map/constraints`
//! whenever the list changes, and again with every repeated summary (the console's merge
//! review). A [`ConstraintDecision`] (reject or restore) is applied at the next update;
//! the operator's rejections are part of the digest, so rejecting changes version and
//! digest, and restoring returns to the digest of the same set without the rejection.
//!
//! A follower adopts the summary of the master its election chose; its `map_version()`
//! and `global_from_local()` answer from it. A node that becomes master rebuilds the
//! merge from what it holds; its version numbers continue after the last version it
//! adopted (the digest, a function of the content, is what nodes agree on).
//!
//! The update itself is [`merge_job::compute`], a pure function of what the master holds.
//! With [`MergeExecution::Inline`] (the default: the simulator's lockstep mission and the
//! tests, deterministic) it runs inside `poll`; with [`MergeExecution::Background`] (the
//! agent) it runs on the [`MergeWorker`] thread and its result is published at the first
//! poll after it finished, so a merge that takes seconds never holds up the robot.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use meshslam_slam::Pose2;
use meshslam_slam::merge::{InterConstraintId, MapMerger, MergeOptions};
use meshslam_wire::{
    ConstraintDecision, ConstraintList, GlobalMapSummary, GlobalMapTile, MapVersion, MissionId,
    RobotId, SubmapId, keys,
};

use super::Outbound;
use super::TrafficClass;
use super::merge_job::{self, MergeDone, MergeJob, MergeState, Outcome};
use super::merge_worker::{MergeWorker, Taken};
use super::outbox::Outbox;
use super::replication::HeldSubmap;

/// How the master paces the merge.
#[derive(Debug, Clone, PartialEq)]
pub struct MasterOptions {
    pub merge: MergeOptions,
    /// Least time between two merge updates.
    pub update_period_ns: u64,
    /// Inter-robot matches tried per update.
    pub max_matches: usize,
    /// Sub-maps fed into the merge per update.
    pub max_new_submaps: usize,
    /// Repeat period of the summary.
    pub summary_period_ns: u64,
    /// Cell size of the rendered global map.
    pub resolution_m: f64,
    /// Information matrix of the chain between consecutive sub-maps of one robot.
    pub chain_information: [[f64; 3]; 3],
}

impl Default for MasterOptions {
    fn default() -> Self {
        Self {
            merge: MergeOptions::default(),
            update_period_ns: 500_000_000,
            max_matches: 8,
            max_new_submaps: 32,
            summary_period_ns: 2_000_000_000,
            resolution_m: 0.1,
            // 10 cm and 0.05 rad (1 σ) between consecutive sub-maps.
            chain_information: [[100.0, 0.0, 0.0], [0.0, 100.0, 0.0], [0.0, 0.0, 400.0]],
        }
    }
}

/// What the merge state is, for status and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MasterCounters {
    pub updates: u64,
    pub versions_published: u64,
    pub summaries_out: u64,
    pub tiles_out: u64,
    pub summaries_adopted: u64,
    pub merge_errors: u64,
    pub constraint_lists_out: u64,
}

/// Where the master's merge update runs (see the module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum MergeExecution {
    /// Inside `poll`: deterministic.
    #[default]
    Inline,
    /// On the merge thread; the result is published at a later poll.
    Background,
}

#[derive(Debug)]
struct Merging {
    /// The merge, or `None` while an update has it on the merge thread.
    state: Option<MergeState>,
    /// This master term (results of older terms are dropped).
    term: u64,
    published: Option<GlobalMapSummary>,
    published_list: Option<ConstraintList>,
    tile_hashes: BTreeMap<(i32, i32), [u8; 8]>,
    next_update_ns: u64,
    next_summary_ns: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct GlobalMap {
    me: RobotId,
    options: Arc<MasterOptions>,
    merging: Option<Merging>,
    /// Master terms started so far.
    terms: u64,
    /// The merge thread, with [`MergeExecution::Background`].
    worker: Option<MergeWorker>,
    /// The latest summary of the master this node follows (its own while master).
    adopted: Option<GlobalMapSummary>,
    adopted_ns: Option<u64>,
    /// The operator's latest decision per constraint (kept by everyone: a new master
    /// applies them).
    decisions: BTreeMap<InterConstraintId, bool>,
    counters: MasterCounters,
}

impl GlobalMap {
    pub fn new(me: RobotId, options: MasterOptions) -> Self {
        Self {
            me,
            options: Arc::new(options),
            merging: None,
            terms: 0,
            worker: None,
            adopted: None,
            adopted_ns: None,
            decisions: BTreeMap::new(),
            counters: MasterCounters::default(),
        }
    }

    /// Chooses where merge updates run. Background needs a thread; when it cannot be
    /// started the updates stay inline (logged).
    pub fn set_execution(&mut self, execution: MergeExecution) {
        self.worker = match execution {
            MergeExecution::Inline => None,
            MergeExecution::Background => match MergeWorker::spawn() {
                Ok(w) => Some(w),
                Err(err) => {
                    tracing::warn!(%err, "cannot start the merge thread; merging inline");
                    None
                }
            },
        };
    }

    pub fn execution(&self) -> MergeExecution {
        if self.worker.is_some() {
            MergeExecution::Background
        } else {
            MergeExecution::Inline
        }
    }

    pub fn counters(&self) -> MasterCounters {
        self.counters
    }

    /// The summary this node holds (adopted, or published while master).
    pub fn summary(&self) -> Option<&GlobalMapSummary> {
        self.adopted.as_ref()
    }

    /// When the current summary was adopted or published.
    pub fn adopted_ns(&self) -> Option<u64> {
        self.adopted_ns
    }

    pub fn version(&self) -> Option<MapVersion> {
        self.adopted.as_ref().map(|s| s.version)
    }

    /// Where `robot`'s local frame sits in the global frame, per the held summary.
    pub fn global_from_local(&self, robot: RobotId) -> Option<Pose2> {
        let s = self.adopted.as_ref()?;
        let p = s.robots.iter().find(|p| p.robot == robot)?;
        Some(Pose2::new(
            f64::from(p.x_m),
            f64::from(p.y_m),
            f64::from(p.theta_rad),
        ))
    }

    /// Whether this node is master (merging).
    pub fn is_master(&self) -> bool {
        self.merging.is_some()
    }

    /// The merger while master and not out on the merge thread (inspection, the
    /// console's constraint list, the frontier assignment).
    pub fn merger(&self) -> Option<&MapMerger> {
        self.merging
            .as_ref()
            .and_then(|m| m.state.as_ref())
            .map(|s| &s.merger)
    }

    /// An operator decision from the mesh.
    pub fn on_decision(&mut self, d: &ConstraintDecision) {
        self.decisions.insert(
            InterConstraintId {
                a: merge_job::key(d.a),
                b: merge_job::key(d.b),
            },
            d.reject,
        );
    }

    /// A summary from the mesh, sent by `from`; adopted when `from` is our master.
    pub fn on_summary(&mut self, now_ns: u64, master: Option<RobotId>, s: GlobalMapSummary) {
        if self.merging.is_some() || master != Some(s.master) {
            return;
        }
        if self.adopted.as_ref().map(|a| a.version) != Some(s.version) {
            self.counters.summaries_adopted += 1;
            self.adopted_ns = Some(now_ns);
        }
        self.adopted = Some(s);
    }

    /// A fresh merge state (a new term, or the merge thread lost the old one).
    fn new_state(&self) -> Option<MergeState> {
        match MapMerger::new(self.options.merge.clone()) {
            Ok(merger) => Some(MergeState::new(merger)),
            Err(err) => {
                tracing::error!(%err, "merge options invalid; cannot act as master");
                None
            }
        }
    }

    /// Becomes master or follower as the election says.
    pub fn set_master(&mut self, is_master: bool) {
        match (is_master, self.merging.is_some()) {
            (true, false) => {
                if let Some(state) = self.new_state() {
                    self.terms += 1;
                    self.merging = Some(Merging {
                        state: Some(state),
                        term: self.terms,
                        published: None,
                        published_list: None,
                        tile_hashes: BTreeMap::new(),
                        next_update_ns: 0,
                        next_summary_ns: 0,
                    });
                }
            }
            (false, true) => self.merging = None,
            _ => {}
        }
    }

    /// Waits up to `timeout` for an update on the merge thread and takes its state back
    /// without publishing (the agent's shutdown: the node is inspected afterwards).
    pub fn settle(&mut self, timeout: Duration) {
        let deadline = std::time::Instant::now() + timeout;
        while let Some(m) = &self.merging
            && m.state.is_none()
        {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let Some(worker) = &self.worker else { return };
            match worker.wait(left) {
                Taken::Done(done) => {
                    if let Some(m) = self.merging.as_mut()
                        && m.term == done.term
                    {
                        m.state = Some(done.state);
                    }
                }
                Taken::Pending | Taken::Dead => return,
            }
        }
    }

    /// While master: takes a finished update, starts the next one at its pace, and
    /// repeats the summary between updates.
    pub fn poll<'a>(
        &mut self,
        now_ns: u64,
        mission: &MissionId,
        held: impl Iterator<Item = (&'a SubmapId, &'a Arc<HeldSubmap>)>,
        outbox: &mut Outbox,
        out: &mut Vec<Outbound>,
    ) {
        if self.merging.is_none() {
            return;
        }
        let mut publish = Publish {
            mission,
            now_ns,
            outbox,
            out,
        };
        self.take_finished(&mut publish);
        let Some(m) = self.merging.as_mut() else {
            return;
        };
        if now_ns < m.next_update_ns || m.state.is_none() {
            if now_ns >= m.next_summary_ns
                && let Some(s) = &m.published
            {
                m.next_summary_ns = now_ns + self.options.summary_period_ns;
                publish.summary(&mut self.counters, s.clone());
                if let Some(list) = &m.published_list {
                    publish.list(&mut self.counters, list.clone());
                }
            }
            return;
        }
        let Some(state) = m.state.take() else {
            return;
        };
        m.next_update_ns = now_ns + self.options.update_period_ns;
        self.counters.updates += 1;
        let job = MergeJob {
            term: m.term,
            state,
            held: held.map(|(id, s)| (*id, Arc::clone(s))).collect(),
            decisions: self.decisions.clone(),
            options: Arc::clone(&self.options),
            me: self.me,
            last: m
                .published
                .as_ref()
                .or(self.adopted.as_ref())
                .map(|p| p.version),
            last_is_own: m.published.is_some(),
        };
        let job = match &self.worker {
            Some(worker) => match worker.submit(Box::new(job)) {
                Ok(()) => return,
                // An update of an older term still queued: this one runs inline.
                Err(job) => *job,
            },
            None => job,
        };
        let done = merge_job::compute(job);
        self.apply(done, &mut publish);
    }

    /// Takes what the merge thread finished (results of older terms are dropped).
    fn take_finished(&mut self, publish: &mut Publish<'_>) {
        loop {
            let Some(worker) = &self.worker else { return };
            match worker.try_take() {
                Taken::Pending => return,
                Taken::Done(done) => self.apply(*done, publish),
                Taken::Dead => {
                    tracing::error!(
                        "the merge thread died; this update is lost, rebuilding the merge inline"
                    );
                    self.worker = None;
                    let state = self.new_state();
                    if let Some(m) = self.merging.as_mut()
                        && m.state.is_none()
                    {
                        m.state = state;
                    }
                    return;
                }
            }
        }
    }

    /// Publishes what an update produced.
    fn apply(&mut self, done: MergeDone, publish: &mut Publish<'_>) {
        let Some(m) = self.merging.as_mut() else {
            return;
        };
        if done.term != m.term {
            return;
        }
        m.state = Some(done.state);
        self.counters.merge_errors += done.errors;
        match done.outcome {
            Outcome::Failed => {}
            Outcome::Unchanged { list } => {
                if m.published_list.as_ref() != Some(&list) {
                    m.published_list = Some(list.clone());
                    publish.list(&mut self.counters, list);
                }
            }
            Outcome::Changed {
                summary,
                tiles,
                list,
            } => {
                for tile in tiles {
                    if m.tile_hashes.get(&(tile.tx, tile.ty)) != Some(&tile.hash) {
                        m.tile_hashes.insert((tile.tx, tile.ty), tile.hash);
                        publish.tile(&mut self.counters, tile);
                    }
                }
                self.counters.versions_published += 1;
                m.next_summary_ns = publish.now_ns + self.options.summary_period_ns;
                m.published = Some(summary.clone());
                self.adopted_ns = Some(publish.now_ns);
                self.adopted = Some(summary.clone());
                publish.summary(&mut self.counters, summary);
                m.published_list = Some(list.clone());
                publish.list(&mut self.counters, list);
            }
        }
    }

    /// The constraint list last published while master.
    pub fn constraint_list(&self) -> Option<&ConstraintList> {
        self.merging.as_ref()?.published_list.as_ref()
    }
}

/// Where one poll's global-map messages go, each counted as it is queued.
struct Publish<'a> {
    mission: &'a MissionId,
    now_ns: u64,
    outbox: &'a mut Outbox,
    out: &'a mut Vec<Outbound>,
}

impl Publish<'_> {
    fn summary(&mut self, counters: &mut MasterCounters, summary: GlobalMapSummary) {
        counters.summaries_out += 1;
        let key = keys::global_map(self.mission);
        self.outbox
            .push(self.out, key, self.now_ns, summary, TrafficClass::Submap);
    }

    fn list(&mut self, counters: &mut MasterCounters, list: ConstraintList) {
        counters.constraint_lists_out += 1;
        let key = keys::constraint_list(self.mission);
        self.outbox
            .push(self.out, key, self.now_ns, list, TrafficClass::Submap);
    }

    fn tile(&mut self, counters: &mut MasterCounters, tile: GlobalMapTile) {
        counters.tiles_out += 1;
        let key = keys::global_map_tile(self.mission, tile.tx, tile.ty);
        self.outbox
            .push(self.out, key, self.now_ns, tile, TrafficClass::Submap);
    }
}
