//! One merge update of the master, as a pure function of its inputs: feed the held
//! sub-maps the merge lacks (with the chain constraints between consecutive seqs), apply
//! the operator's decisions, try the pending inter-robot matches, and, when the digest
//! changed, render the main component into wire tiles and build the summary and the
//! constraint list. [`compute`] owns everything it touches, so [`super::master`] runs it
//! inline (lockstep, deterministic) or on the [`super::merge_worker`] thread (the agent:
//! an update takes seconds on a big map and nothing else may wait for it).

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use meshslam_slam::Pose2;
use meshslam_slam::grid::{CellIndex, OccupancyGrid};
use meshslam_slam::merge::{
    InterConstraintId, InterStatus, IntraConstraint, MapMerger, MergeError, MergeSubmap,
    RobotId as MergeRobot, SubmapKey,
};
use meshslam_slam::submap::SubmapIndex as SlamIndex;
use meshslam_wire::msg::map::{
    MAX_GLOBAL_TILES, MAX_LISTED_CONSTRAINTS, MAX_PLACED_ROBOTS, TILE_CELLS, UNKNOWN_CELL,
};
use meshslam_wire::{
    ConstraintList, ConstraintStatus, GlobalMapSummary, GlobalMapTile, ListedConstraint,
    MapVersion, RobotId, RobotPlacement, SubmapId,
};

use super::master::MasterOptions;
use super::replication::{HeldSubmap, to_merge_slam};

/// What the master keeps between updates (moved into a job and back).
#[derive(Debug)]
pub struct MergeState {
    pub merger: MapMerger,
    /// Sub-maps fed into the merger.
    pub fed: BTreeSet<SubmapId>,
    /// Decisions applied to the merger (pair → reject).
    pub applied: BTreeMap<InterConstraintId, bool>,
}

impl MergeState {
    pub fn new(merger: MapMerger) -> Self {
        Self {
            merger,
            fed: BTreeSet::new(),
            applied: BTreeMap::new(),
        }
    }
}

/// Everything one update needs.
#[derive(Debug)]
pub struct MergeJob {
    /// Which master term the job belongs to (a result of an older term is dropped).
    pub term: u64,
    pub state: MergeState,
    pub held: BTreeMap<SubmapId, Arc<HeldSubmap>>,
    pub decisions: BTreeMap<InterConstraintId, bool>,
    pub options: Arc<MasterOptions>,
    pub me: RobotId,
    /// The version the next one continues from (published, or else adopted).
    pub last: Option<MapVersion>,
    /// Whether this master published `last` itself.
    pub last_is_own: bool,
}

/// What an update produced.
#[derive(Debug)]
pub enum Outcome {
    /// The merge update failed; the previous version stands.
    Failed,
    /// Same digest as the published version; the constraint statuses may have changed.
    Unchanged { list: ConstraintList },
    /// A version to publish.
    Changed {
        summary: GlobalMapSummary,
        tiles: Vec<GlobalMapTile>,
        list: ConstraintList,
    },
}

/// A finished job: the state back, the errors met (each logged), the outcome.
#[derive(Debug)]
pub struct MergeDone {
    pub term: u64,
    pub state: MergeState,
    pub errors: u64,
    pub outcome: Outcome,
}

/// Runs one update (see the module docs).
pub fn compute(job: MergeJob) -> MergeDone {
    let MergeJob {
        term,
        mut state,
        held,
        decisions,
        options,
        me,
        last,
        last_is_own,
    } = job;
    let mut errors = 0;
    if let Err(err) = feed(&mut state, &held, &options) {
        errors += 1;
        tracing::warn!(%err, "a sub-map was refused by the merge");
    }
    for (id, reject) in &decisions {
        if state.applied.get(id) == Some(reject) {
            continue;
        }
        let r = if *reject {
            state.merger.reject(*id)
        } else {
            state.merger.unreject(*id)
        };
        match r {
            Ok(()) => {
                state.applied.insert(*id, *reject);
            }
            // Not matched (yet): tried again at the next update.
            Err(MergeError::UnknownConstraint(_)) => {}
            Err(err) => {
                errors += 1;
                tracing::warn!(%err, "operator decision not applied");
            }
        }
    }
    if let Err(err) = state.merger.update(options.max_matches) {
        tracing::warn!(%err, "merge update failed; the previous version stands");
        return MergeDone {
            term,
            state,
            errors: errors + 1,
            outcome: Outcome::Failed,
        };
    }
    let digest = state.merger.version().digest;
    let unchanged = last.is_some_and(|p| p.digest == digest);
    if let (true, true, Some(last)) = (unchanged, last_is_own, last) {
        let list = constraint_list(&state.merger, last, me);
        return MergeDone {
            term,
            state,
            errors,
            outcome: Outcome::Unchanged { list },
        };
    }
    let last_number = last.map_or(0, |p| p.version);
    let version = MapVersion {
        version: if unchanged {
            last_number
        } else {
            last_number + 1
        },
        digest,
    };
    let merger = &state.merger;
    let grid = merger.render_main(options.resolution_m);
    let tiles = cut_tiles(&grid, version.version, options.resolution_m);
    let stats = merger.stats();
    let main = merger.main_anchor();
    let mut robots: Vec<RobotPlacement> = held
        .keys()
        .map(|id| id.robot)
        .collect::<BTreeSet<_>>()
        .into_iter()
        .filter_map(|r| {
            let (anchor, pose) = merger.world_from_robot(MergeRobot(u32::from(r.0)))?;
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
        resolution_m: options.resolution_m as f32,
        submap_count: u32::try_from(stats.submaps).unwrap_or(u32::MAX),
        constraint_count: u32::try_from(stats.accepted).unwrap_or(u32::MAX),
        tiles: tiles
            .iter()
            .map(|t| meshslam_wire::TileRef {
                tx: t.tx,
                ty: t.ty,
                hash: t.hash,
            })
            .collect(),
        robots,
    };
    let list = constraint_list(merger, version, me);
    MergeDone {
        term,
        state,
        errors,
        outcome: Outcome::Changed {
            summary,
            tiles,
            list,
        },
    }
}

pub fn key(id: SubmapId) -> SubmapKey {
    SubmapKey {
        robot: MergeRobot(u32::from(id.robot.0)),
        index: SlamIndex(id.seq),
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
    m: &mut MergeState,
    held: &BTreeMap<SubmapId, Arc<HeldSubmap>>,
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
        // Decoded here, once per merge state: replication holds the compressed chunks.
        let wire = match submap.decode() {
            Ok(w) => w,
            Err(err) => {
                tracing::error!(%err, robot = %id.robot, seq = id.seq, "a held sub-map cannot be decoded; not merged");
                continue;
            }
        };
        let (slam, robot_from_submap) = to_merge_slam(&wire);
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
fn anchor(s: &HeldSubmap) -> Pose2 {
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
