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

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use meshslam_slam::Pose2;
use meshslam_slam::grid::{CellIndex, OccupancyGrid};
use meshslam_slam::merge::{
    InterConstraintId, InterStatus, IntraConstraint, MapMerger, MergeError, MergeOptions,
    MergeSubmap, RobotId as MergeRobot, SubmapKey,
};
use meshslam_slam::submap::SubmapIndex as SlamIndex;
use meshslam_wire::msg::map::{
    MAX_GLOBAL_TILES, MAX_LISTED_CONSTRAINTS, MAX_PLACED_ROBOTS, TILE_CELLS, UNKNOWN_CELL,
};
use meshslam_wire::{
    ConstraintDecision, ConstraintList, ConstraintStatus, GlobalMapSummary, GlobalMapTile,
    ListedConstraint, MapVersion, MissionId, RobotId, RobotPlacement, Submap, SubmapId, TileRef,
    keys,
};

use super::outbox::Outbox;
use super::replication::to_slam;
use super::{Outbound, TrafficClass};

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

#[derive(Debug)]
struct Merging {
    merger: MapMerger,
    fed: BTreeSet<SubmapId>,
    /// Decisions applied to the merger (pair → reject).
    applied: BTreeMap<InterConstraintId, bool>,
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
    options: MasterOptions,
    merging: Option<Merging>,
    /// The latest summary of the master this node follows (its own while master).
    adopted: Option<GlobalMapSummary>,
    adopted_ns: Option<u64>,
    /// The operator's latest decision per constraint (kept by everyone: a new master
    /// applies them).
    decisions: BTreeMap<InterConstraintId, bool>,
    counters: MasterCounters,
}

fn key(id: SubmapId) -> SubmapKey {
    SubmapKey {
        robot: MergeRobot(u32::from(id.robot.0)),
        index: SlamIndex(id.seq),
    }
}

impl GlobalMap {
    pub fn new(me: RobotId, options: MasterOptions) -> Self {
        Self {
            me,
            options,
            merging: None,
            adopted: None,
            adopted_ns: None,
            decisions: BTreeMap::new(),
            counters: MasterCounters::default(),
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

    /// The merger while master (inspection, the console's constraint list).
    pub fn merger(&self) -> Option<&MapMerger> {
        self.merging.as_ref().map(|m| &m.merger)
    }

    /// An operator decision from the mesh.
    pub fn on_decision(&mut self, d: &ConstraintDecision) {
        self.decisions.insert(
            InterConstraintId {
                a: key(d.a),
                b: key(d.b),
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

    /// Becomes master or follower as the election says.
    pub fn set_master(&mut self, is_master: bool) {
        match (is_master, self.merging.is_some()) {
            (true, false) => match MapMerger::new(self.options.merge.clone()) {
                Ok(merger) => {
                    self.merging = Some(Merging {
                        merger,
                        fed: BTreeSet::new(),
                        applied: BTreeMap::new(),
                        published: None,
                        published_list: None,
                        tile_hashes: BTreeMap::new(),
                        next_update_ns: 0,
                        next_summary_ns: 0,
                    });
                }
                Err(err) => {
                    tracing::error!(%err, "merge options invalid; cannot act as master");
                }
            },
            (false, true) => self.merging = None,
            _ => {}
        }
    }

    /// While master: feeds new sub-maps, updates the merge at its pace, publishes.
    pub fn poll<'a>(
        &mut self,
        now_ns: u64,
        mission: &MissionId,
        held: impl Iterator<Item = (&'a SubmapId, &'a Arc<Submap>)>,
        outbox: &mut Outbox,
        out: &mut Vec<Outbound>,
    ) {
        let me = self.me;
        let Some(m) = self.merging.as_mut() else {
            return;
        };
        if now_ns < m.next_update_ns {
            if now_ns >= m.next_summary_ns
                && let Some(s) = &m.published
            {
                m.next_summary_ns = now_ns + self.options.summary_period_ns;
                self.counters.summaries_out += 1;
                outbox.push(
                    out,
                    keys::global_map(mission),
                    now_ns,
                    s.clone(),
                    TrafficClass::Submap,
                );
                if let Some(list) = &m.published_list {
                    self.counters.constraint_lists_out += 1;
                    outbox.push(
                        out,
                        keys::constraint_list(mission),
                        now_ns,
                        list.clone(),
                        TrafficClass::Submap,
                    );
                }
            }
            return;
        }
        m.next_update_ns = now_ns + self.options.update_period_ns;
        self.counters.updates += 1;
        let held: BTreeMap<SubmapId, &Arc<Submap>> = held.map(|(id, s)| (*id, s)).collect();
        if let Err(err) = feed(m, &held, &self.options) {
            self.counters.merge_errors += 1;
            tracing::warn!(%err, "a sub-map was refused by the merge");
        }
        for (id, reject) in &self.decisions {
            if m.applied.get(id) == Some(reject) {
                continue;
            }
            let r = if *reject {
                m.merger.reject(*id)
            } else {
                m.merger.unreject(*id)
            };
            match r {
                Ok(()) => {
                    m.applied.insert(*id, *reject);
                }
                // Not matched (yet): tried again at the next update.
                Err(MergeError::UnknownConstraint(_)) => {}
                Err(err) => {
                    self.counters.merge_errors += 1;
                    tracing::warn!(%err, "operator decision not applied");
                }
            }
        }
        if let Err(err) = m.merger.update(self.options.max_matches) {
            self.counters.merge_errors += 1;
            tracing::warn!(%err, "merge update failed; the previous version stands");
            return;
        }
        let digest = m.merger.version().digest;
        let unchanged = m
            .published
            .as_ref()
            .or(self.adopted.as_ref())
            .is_some_and(|p| p.version.digest == digest);
        if unchanged && let Some(published) = &m.published {
            // The statuses can change without the digest (a new outlier match).
            let list = constraint_list(&m.merger, published.version, me);
            if m.published_list.as_ref() != Some(&list) {
                self.counters.constraint_lists_out += 1;
                m.published_list = Some(list.clone());
                outbox.push(
                    out,
                    keys::constraint_list(mission),
                    now_ns,
                    list,
                    TrafficClass::Submap,
                );
            }
            return;
        }
        let last_number = m
            .published
            .as_ref()
            .or(self.adopted.as_ref())
            .map_or(0, |p| p.version.version);
        let number = if unchanged {
            last_number
        } else {
            last_number + 1
        };
        let version = MapVersion {
            version: number,
            digest,
        };
        let grid = m.merger.render_main(self.options.resolution_m);
        let tiles = cut_tiles(&grid, number, self.options.resolution_m);
        let mut refs = Vec::with_capacity(tiles.len());
        for tile in tiles {
            refs.push(TileRef {
                tx: tile.tx,
                ty: tile.ty,
                hash: tile.hash,
            });
            if m.tile_hashes.get(&(tile.tx, tile.ty)) != Some(&tile.hash) {
                m.tile_hashes.insert((tile.tx, tile.ty), tile.hash);
                self.counters.tiles_out += 1;
                outbox.push(
                    out,
                    keys::global_map_tile(mission, tile.tx, tile.ty),
                    now_ns,
                    tile,
                    TrafficClass::Submap,
                );
            }
        }
        let stats = m.merger.stats();
        let main = m.merger.main_anchor();
        let mut robots: Vec<RobotPlacement> = held
            .keys()
            .map(|id| id.robot)
            .collect::<BTreeSet<_>>()
            .into_iter()
            .filter_map(|r| {
                let (anchor, pose) = m.merger.world_from_robot(MergeRobot(u32::from(r.0)))?;
                (Some(anchor) == main).then_some(())?;
                #[allow(clippy::cast_possible_truncation)]
                Some(RobotPlacement {
                    robot: r,
                    x_m: pose.x_m as f32,
                    y_m: pose.y_m as f32,
                    theta_rad: pose.theta_rad as f32,
                })
            })
            .collect();
        robots.truncate(MAX_PLACED_ROBOTS);
        let summary = GlobalMapSummary {
            version,
            master: me,
            #[allow(clippy::cast_possible_truncation)]
            resolution_m: self.options.resolution_m as f32,
            submap_count: u32::try_from(stats.submaps).unwrap_or(u32::MAX),
            constraint_count: u32::try_from(stats.accepted).unwrap_or(u32::MAX),
            tiles: refs,
            robots,
        };
        self.counters.versions_published += 1;
        self.counters.summaries_out += 1;
        m.next_summary_ns = now_ns + self.options.summary_period_ns;
        m.published = Some(summary.clone());
        self.adopted_ns = Some(now_ns);
        self.adopted = Some(summary.clone());
        outbox.push(
            out,
            keys::global_map(mission),
            now_ns,
            summary,
            TrafficClass::Submap,
        );
        let list = constraint_list(&m.merger, version, me);
        self.counters.constraint_lists_out += 1;
        m.published_list = Some(list.clone());
        outbox.push(
            out,
            keys::constraint_list(mission),
            now_ns,
            list,
            TrafficClass::Submap,
        );
    }

    /// The constraint list last published while master.
    pub fn constraint_list(&self) -> Option<&ConstraintList> {
        self.merging.as_ref()?.published_list.as_ref()
    }
}

fn submap_id(k: SubmapKey) -> Option<SubmapId> {
    Some(SubmapId {
        robot: RobotId(u16::try_from(k.robot.0).ok()?),
        seq: k.index.0,
    })
}

fn wire_status(s: InterStatus) -> ConstraintStatus {
    match s {
        InterStatus::Accepted => ConstraintStatus::Accepted,
        InterStatus::RejectedByOperator => ConstraintStatus::RejectedByOperator,
        InterStatus::RejectedByConsistency => ConstraintStatus::RejectedByConsistency,
        InterStatus::RejectedByGraph => ConstraintStatus::RejectedByGraph,
    }
}

/// The merger's inter-robot constraints as the wire lists them (sorted by id; beyond
/// [`MAX_LISTED_CONSTRAINTS`], accepted and operator-rejected ones are kept first).
fn constraint_list(merger: &MapMerger, version: MapVersion, master: RobotId) -> ConstraintList {
    let all = merger.inter_constraints();
    let total = u32::try_from(all.len()).unwrap_or(u32::MAX);
    let mut listed: Vec<ListedConstraint> = all
        .into_iter()
        .filter_map(|c| {
            #[allow(clippy::cast_possible_truncation)]
            Some(ListedConstraint {
                a: submap_id(c.id.a)?,
                b: submap_id(c.id.b)?,
                x_m: c.a_from_b.x_m as f32,
                y_m: c.a_from_b.y_m as f32,
                theta_rad: c.a_from_b.theta_rad as f32,
                score: (c.score as f32).clamp(0.0, 1.0),
                status: wire_status(c.status),
            })
        })
        .filter(|c| c.x_m.is_finite() && c.y_m.is_finite() && c.theta_rad.is_finite())
        .collect();
    if listed.len() > MAX_LISTED_CONSTRAINTS {
        // Stable: within a priority, id order stays.
        listed.sort_by_key(|c| {
            !matches!(
                c.status,
                ConstraintStatus::Accepted | ConstraintStatus::RejectedByOperator
            )
        });
        listed.truncate(MAX_LISTED_CONSTRAINTS);
        listed.sort_by_key(|c| (c.a, c.b));
    }
    ConstraintList {
        version,
        master,
        total: total.max(u32::try_from(listed.len()).unwrap_or(u32::MAX)),
        constraints: listed,
    }
}

fn feed(
    m: &mut Merging,
    held: &BTreeMap<SubmapId, &Arc<Submap>>,
    options: &MasterOptions,
) -> Result<(), MergeError> {
    let mut fed_now = 0;
    for (id, submap) in held {
        if fed_now >= options.max_new_submaps {
            break;
        }
        if m.fed.contains(id) {
            continue;
        }
        let (slam, robot_from_submap) = to_slam(submap);
        m.fed.insert(*id);
        fed_now += 1;
        m.merger.add_submap(MergeSubmap {
            key: key(*id),
            robot_from_submap,
            submap: slam,
            content_hash: submap.content_hash(),
        })?;
        // Chains to the previous and next seq when both are fed.
        for (from, to) in [
            (id.seq.checked_sub(1), Some(id.seq)),
            (Some(id.seq), id.seq.checked_add(1)),
        ] {
            let (Some(from), Some(to)) = (from, to) else {
                continue;
            };
            let f = SubmapId {
                robot: id.robot,
                seq: from,
            };
            let t = SubmapId {
                robot: id.robot,
                seq: to,
            };
            if !(m.fed.contains(&f) && m.fed.contains(&t)) {
                continue;
            }
            let (Some(fs), Some(ts)) = (held.get(&f), held.get(&t)) else {
                continue;
            };
            let (pf, pt) = (anchor(fs), anchor(ts));
            m.merger.add_intra_constraint(IntraConstraint {
                robot: MergeRobot(u32::from(id.robot.0)),
                from: SlamIndex(from),
                to: SlamIndex(to),
                from_from_to: pf.between(&pt),
                information: options.chain_information,
            })?;
        }
    }
    Ok(())
}

/// `local_from_submap` as the wire carries it.
fn anchor(s: &Submap) -> Pose2 {
    let g = s.geometry();
    Pose2::new(
        f64::from(g.anchor_x_m),
        f64::from(g.anchor_y_m),
        f64::from(g.anchor_theta_rad),
    )
}

/// The rendered grid cut into wire tiles (tiles with no known cell are left out), in
/// (ty, tx) order, at most [`MAX_GLOBAL_TILES`].
fn cut_tiles(grid: &OccupancyGrid, version: u64, resolution_m: f64) -> Vec<GlobalMapTile> {
    let b = grid.bounds();
    if b.is_empty() {
        return Vec::new();
    }
    let side = i32::from(TILE_CELLS);
    let mut tiles = Vec::new();
    #[allow(clippy::cast_possible_truncation)]
    let res = resolution_m as f32;
    for ty in b.min.y.div_euclid(side)..=b.max.y.div_euclid(side) {
        for tx in b.min.x.div_euclid(side)..=b.max.x.div_euclid(side) {
            let mut any = false;
            let mut cells = Vec::with_capacity((side * side).unsigned_abs() as usize);
            for row in 0..side {
                for col in 0..side {
                    let c = CellIndex::new(tx * side + col, ty * side + row);
                    if grid.is_known(c) {
                        any = true;
                        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                        cells.push((grid.probability(c) * 100.0).round().clamp(0.0, 100.0) as u8);
                    } else {
                        cells.push(UNKNOWN_CELL);
                    }
                }
            }
            if !any {
                continue;
            }
            if tiles.len() >= MAX_GLOBAL_TILES {
                tracing::warn!("global map larger than {MAX_GLOBAL_TILES} tiles; cut");
                return tiles;
            }
            match GlobalMapTile::new(version, tx, ty, res, &cells) {
                Ok(t) => tiles.push(t),
                Err(err) => tracing::error!(%err, "a global map tile cannot be built; left out"),
            }
        }
    }
    tiles
}
