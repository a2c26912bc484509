//! What a mission measured, against the simulator's ground truth.
//!
//! - ATE per robot (Eq. 30): the agent's SLAM trajectory in its local frame against the
//!   true path expressed in that frame (the local frame starts at the robot's true start
//!   pose), start-aligned and best-fit; in the global frame too once the node reports
//!   `global_from_local` (best fit against world truth, since the global frame is the
//!   master's choice), and once more with ONE transform for all robots together
//!   ([`MissionReport::global_common_fit`]), which a wrong inter-robot alignment cannot hide
//!   from.
//! - Coverage: share of the free area reachable from home that some robot's map knows
//!   (each local map placed in the world by its robot's true start pose), and KQ (Eq. 31).
//! - Objects of interest: what reached the console, placed in the world the same way and
//!   de-duplicated; precision and recall against the site's objects (match: same kind,
//!   within [`OOI_MATCH_M`]).
//! - Danger zones (ground truth): per robot, the time its footprint was over one of the
//!   site's zones and how often it entered; what the console marked and what each robot
//!   applied ([`super::marks`]).
//! - Mesh traffic per class, partitions over time, scenario events and relay drops.
//! - Relays: standing and dropped ones, what they forwarded, and the planner's proposal
//!   on the explored map ([`super::relays`]); with `--compare-no-mesh`, the same mission
//!   without the mesh side by side ([`super::compare`]).
//!
//! The report holds nothing that depends on the host (no wall-clock time), so two runs
//! with the same arguments serialise to the same bytes; timing is reported separately.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use meshslam_slam::Pose2;
use meshslam_slam::explore::{CellClass, NavGrid, coverage_index_kq, coverage_with};
use meshslam_slam::grid::{CellIndex, OccupancyGrid};
use meshslam_slam::ooi::{ObjectKind, OoiObservation, OoiRegistry};
use meshslam_wire::OoiKind;
use serde::Serialize;

use super::compare::NoMeshComparison;
use super::engine::Engine;
use super::net::ClassStats;
use super::relays::{RelaysReport, relays_report};
use crate::metrics::ate::{AteReport, CommonFitReport, StampedPose, ate_report, common_fit};
use crate::output::map::{MapRaster, write_map_server, write_png};
use crate::output::metrics_json::write_json;
use crate::output::trajectory::write_trajectory;
use crate::slam_cmd::raster_of;
use crate::world::Cell;

/// A reported object within this distance of a true one (same kind) found it.
pub const OOI_MATCH_M: f64 = 1.0;

/// Resolution the robots' maps are rendered at for scoring and output.
pub const MAP_RESOLUTION_M: f64 = 0.05;

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RobotReport {
    pub name: String,
    pub start: [f64; 3],
    pub driven_m: f64,
    /// Ticks in which the walls (the grid) stopped or deflected it.
    pub collisions: u64,
    /// Ticks in which another robot's body stopped or deflected it.
    pub robot_collisions: u64,
    pub scans: u64,
    pub submaps: usize,
    /// Local frame against ground truth.
    pub ate_local: Option<AteReport>,
    /// Global frame (after the master's merge) against ground truth, best fit.
    pub ate_global: Option<AteReport>,
    /// Share of the reachable area this robot's map alone knows.
    pub coverage: f64,
    pub autonomy: String,
    pub plans: u64,
    pub stuck: u64,
    /// Share of the mission time this robot drove to a goal the master assigned (the
    /// rest of its driving was to goals it chose alone); its current agent only.
    pub master_assigned_share: f64,
    pub restarts: u32,
    pub alive_at_end: bool,
    pub messages_out: u64,
    pub bytes_out: u64,
    pub messages_in: u64,
    pub messages_rejected: u64,
    pub objects_located: u64,
    pub objects_seen_by_camera: usize,
    /// Peers this robot sees alive at the end.
    pub peers_alive: Vec<String>,
    /// Ground truth: time with the footprint over a site danger zone, and entries.
    pub danger_inside_s: f64,
    pub danger_entries: u64,
    /// Danger-zone marks its planner avoided at the end, and those it held in the global
    /// frame without a `global_from_local` to place them.
    pub danger_marks_applied: u64,
    pub danger_marks_pending: u64,
}

/// The site's danger zones, what the console marked and what the robots did.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DangerReport {
    /// Danger zones of the site (rectangles).
    pub zones: usize,
    /// Disc marks the console placed for them (0 with `--no-danger-marks`).
    pub marks: usize,
    /// Mark messages the console published (at the start and every 5 s).
    pub mark_messages: u64,
    /// All robots together: time over a zone, entries.
    pub inside_s: f64,
    pub entries: u64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ObjectMatch {
    pub kind: String,
    pub position_m: [f64; 2],
    pub robots: Vec<u32>,
    /// Ground-truth id and distance when it matched one.
    pub truth_id: Option<u32>,
    pub error_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ObjectsReport {
    pub truth: usize,
    /// True objects some camera saw at least once.
    pub seen_by_camera: usize,
    /// Objects (robot, id) that reached the console.
    pub reported: usize,
    /// After de-duplication across robots.
    pub tracks: Vec<ObjectMatch>,
    pub precision: Option<f64>,
    pub recall: f64,
    pub mean_error_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PartitionChange {
    pub at_s: f64,
    pub groups: Vec<Vec<String>>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MissionReport {
    pub world: String,
    pub robots: u16,
    pub seed: u64,
    pub sim_time_s: f64,
    pub tick_ms: f64,
    pub scenario: Option<String>,
    pub reachable_m2: f64,
    pub seen_m2: f64,
    pub coverage: f64,
    pub kq_m2_per_m: Option<f64>,
    pub per_robot: Vec<RobotReport>,
    /// Every placed robot's trajectory in the global frame (its own `global_from_local`)
    /// scored with one transform for all robots (issue 4, test 1).
    pub global_common_fit: Option<CommonFitReport>,
    pub objects: ObjectsReport,
    pub traffic: BTreeMap<String, ClassStats>,
    /// Poses and statuses the console received per robot.
    pub console_poses: BTreeMap<u16, u64>,
    pub console_statuses: BTreeMap<u16, u64>,
    /// Of those, the statuses that reported radio links.
    pub console_statuses_with_links: BTreeMap<u16, u64>,
    pub partitions: Vec<PartitionChange>,
    pub events: Vec<(f64, String)>,
    pub danger: DangerReport,
    /// The real-time mission only (host-dependent: tick lag, bus and forwarder counters);
    /// absent from lockstep reports, which stay byte-identical per seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime: Option<crate::realtime::RealtimeStats>,
    pub relays: RelaysReport,
    /// The same mission with every mesh link cut (`--compare-no-mesh`).
    pub compare_no_mesh: Option<NoMeshComparison>,
}

/// The maps and trajectories behind a report (for `--out`).
#[derive(Debug)]
pub struct Artifacts {
    pub local_maps: Vec<OccupancyGrid>,
    /// Every robot's map placed in the world by its true start pose (the first robot
    /// that knows a cell wins), on the world's grid.
    pub world_map: MapRaster,
}

fn kind_name(kind: ObjectKind) -> &'static str {
    match kind {
        ObjectKind::Victim => "victim",
        ObjectKind::Hazard => "hazard",
    }
}

fn truth_navgrid(engine: &Engine) -> anyhow::Result<(NavGrid, CellIndex)> {
    let w = &engine.site.world;
    let res = w.resolution_m();
    let [ox, oy] = w.origin_m();
    #[allow(clippy::cast_possible_truncation)]
    let origin = CellIndex::new((ox / res).round() as i32, (oy / res).round() as i32);
    let mut nav = NavGrid::new(res, origin, w.width(), w.height()).context("truth grid")?;
    for iy in 0..w.height() {
        for ix in 0..w.width() {
            #[allow(clippy::cast_possible_wrap, clippy::cast_possible_truncation)]
            let (x, y) = (ix as i64, iy as i64);
            let class = match w.cell(x, y) {
                Cell::Free => CellClass::Free,
                Cell::Wall | Cell::Rubble => CellClass::Occupied,
                Cell::Unknown => CellClass::Unknown,
            };
            #[allow(clippy::cast_possible_truncation)]
            nav.set(
                CellIndex::new(origin.x + x as i32, origin.y + y as i32),
                class,
            );
        }
    }
    let home = engine.site.marks.home;
    let start = nav.cell_of(home.x_m, home.y_m);
    Ok((nav, start))
}

fn ate_of(estimate: &[(u64, Pose2)], truth: &[StampedPose], frame: &Pose2) -> Option<AteReport> {
    let est: Vec<StampedPose> = estimate
        .iter()
        .map(|&(stamp_ns, pose)| StampedPose {
            stamp_ns,
            pose: frame.compose(&pose),
        })
        .collect();
    ate_report(&est, truth, 60_000_000)
}

/// Each live robot placed in the global frame: (name, trajectory in the global frame,
/// world truth).
fn global_runs(engine: &Engine) -> Vec<(String, Vec<StampedPose>, &[StampedPose])> {
    engine
        .robots
        .iter()
        .filter_map(|r| {
            let n = r.node.as_ref()?;
            let global_from_local = n.global_from_local()?;
            let est = n
                .mapping()
                .slam()
                .trajectory()
                .iter()
                .map(|&(stamp_ns, pose)| StampedPose {
                    stamp_ns,
                    pose: global_from_local.compose(&pose),
                })
                .collect();
            Some((r.name.clone(), est, r.truth.as_slice()))
        })
        .collect()
}

/// Scores the mission as it stands.
pub fn build(
    engine: &Engine,
    scenario_name: Option<String>,
) -> anyhow::Result<(MissionReport, Artifacts)> {
    let (truth, start_cell) = truth_navgrid(engine)?;
    let local_maps: Vec<OccupancyGrid> = engine
        .robots
        .iter()
        .map(|r| {
            r.node.as_ref().map_or_else(
                || OccupancyGrid::new(MAP_RESOLUTION_M),
                |n| n.mapping().render(MAP_RESOLUTION_M),
            )
        })
        .collect();
    let local_from_world: Vec<Pose2> = engine.robots.iter().map(|r| r.start.inverse()).collect();
    let known_by = |i: usize, c: CellIndex| {
        let (x, y) = truth.cell_center_m(c);
        let (lx, ly) = local_from_world[i].transform_point(x, y);
        let m = &local_maps[i];
        m.is_known(m.cell_of(lx, ly))
    };
    let all = coverage_with(&truth, &[start_cell], |c| {
        (0..local_maps.len()).any(|i| known_by(i, c))
    });
    let per_robot_cov: Vec<f64> = (0..local_maps.len())
        .map(|i| coverage_with(&truth, &[start_cell], |c| known_by(i, c)).fraction)
        .collect();
    let driven: Vec<f64> = engine.robots.iter().map(|r| r.drive.distance_m()).collect();
    let res = truth.resolution_m();
    let reachable_m2 = all.reachable_cells as f64 * res * res;

    // World-frame union map for output.
    let w = &engine.site.world;
    let [ox, oy] = w.origin_m();
    let mut probability = Vec::with_capacity(w.width() * w.height());
    for iy in 0..w.height() {
        for ix in 0..w.width() {
            #[allow(clippy::cast_possible_wrap)]
            let [x, y] = w.cell_centre_m(ix as i64, iy as i64);
            let p = (0..local_maps.len()).find_map(|i| {
                let (lx, ly) = local_from_world[i].transform_point(x, y);
                let m = &local_maps[i];
                let c = m.cell_of(lx, ly);
                m.is_known(c).then(|| m.probability(c))
            });
            probability.push(p);
        }
    }
    let world_map = MapRaster {
        resolution_m: w.resolution_m(),
        origin_x_m: ox,
        origin_y_m: oy,
        width: w.width(),
        height: w.height(),
        probability,
    };
    let relays = relays_report(engine, &world_map)?;

    let mut per_robot = Vec::new();
    for (i, r) in engine.robots.iter().enumerate() {
        let truth_local: Vec<StampedPose> = r
            .truth
            .iter()
            .map(|t| StampedPose {
                stamp_ns: t.stamp_ns,
                pose: local_from_world[i].compose(&t.pose),
            })
            .collect();
        let (ate_local, ate_global, scans, submaps, counters, autonomy, peers) = match &r.node {
            Some(n) => {
                let traj = n.mapping().slam().trajectory();
                let global = n
                    .global_from_local()
                    .and_then(|g| ate_of(&traj, &r.truth, &g));
                let peers = n
                    .peers()
                    .iter()
                    .filter(|(_, p)| p.alive)
                    .map(|(id, _)| format!("{id:?}"))
                    .collect();
                (
                    ate_of(&traj, &truth_local, &Pose2::IDENTITY),
                    global,
                    n.mapping().scans(),
                    n.mapping().finished_submaps().len(),
                    Some((
                        n.counters(),
                        n.autonomy().counters(),
                        n.objects().counters(),
                    )),
                    format!("{:?}", n.autonomy().state()),
                    peers,
                )
            }
            None => (None, None, 0, 0, None, "killed".into(), Vec::new()),
        };
        let (nc, ac, oc) = counters.unwrap_or_default();
        let mc = r
            .node
            .as_ref()
            .map(|n| n.marks().counters())
            .unwrap_or_default();
        let tally = engine.danger.get(i).copied().unwrap_or_default();
        per_robot.push(RobotReport {
            name: r.name.clone(),
            start: [r.start.x_m, r.start.y_m, r.start.theta_rad],
            driven_m: r.drive.distance_m(),
            collisions: r.drive.collisions(),
            robot_collisions: r.drive.robot_collisions(),
            scans,
            submaps,
            ate_local,
            ate_global,
            coverage: per_robot_cov[i],
            autonomy,
            plans: ac.plans,
            stuck: ac.stuck,
            master_assigned_share: if engine.now_ns() > 0 {
                ac.driving_assigned_ns as f64 / engine.now_ns() as f64
            } else {
                0.0
            },
            restarts: r.restarts,
            alive_at_end: r.node.is_some(),
            messages_out: nc.messages_out,
            bytes_out: nc.bytes_out,
            messages_in: nc.messages_in,
            messages_rejected: nc.messages_rejected,
            objects_located: oc.located,
            objects_seen_by_camera: r.seen_objects.len(),
            peers_alive: peers,
            danger_inside_s: tally.inside_ns as f64 * 1e-9,
            danger_entries: tally.entries,
            danger_marks_applied: mc.danger_zones_applied,
            danger_marks_pending: mc.pending_global,
        });
    }

    // Objects of interest that reached the console, into the world frame, de-duplicated.
    let mut registry = OoiRegistry::default();
    for ((robot, _), o) in &engine.console.objects {
        let Some(i) = engine.robots.iter().position(|r| r.id.0 == *robot) else {
            continue;
        };
        let start = engine.robots[i].start;
        let (x, y) = start.transform_point(f64::from(o.x_m), f64::from(o.y_m));
        let (s, c) = start.theta_rad.sin_cos();
        let m = [
            [f64::from(o.covariance[0]), f64::from(o.covariance[1])],
            [f64::from(o.covariance[1]), f64::from(o.covariance[2])],
        ];
        // R Σ Rᵀ.
        let r = [[c, -s], [s, c]];
        let mut cov = [[0.0; 2]; 2];
        for a in 0..2 {
            for b in 0..2 {
                cov[a][b] = (0..2)
                    .map(|k| (0..2).map(|l| r[a][k] * m[k][l] * r[b][l]).sum::<f64>())
                    .sum();
            }
        }
        registry.insert(&OoiObservation {
            kind: if o.kind == OoiKind::Victim {
                ObjectKind::Victim
            } else {
                ObjectKind::Hazard
            },
            position_m: [x, y],
            covariance_m2: cov,
            robot: u32::from(*robot),
            stamp_ns: o.first_seen_ns,
        });
    }
    let truth_objects = &engine.site.marks.objects;
    let mut used = vec![false; truth_objects.len()];
    let mut tracks = Vec::new();
    let mut errors = Vec::new();
    for t in registry.tracks() {
        let best = truth_objects
            .iter()
            .enumerate()
            .filter(|(j, o)| !used[*j] && o.kind == t.kind)
            .map(|(j, o)| (j, (o.x_m - t.position_m[0]).hypot(o.y_m - t.position_m[1])))
            .filter(|(_, d)| *d <= OOI_MATCH_M)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((j, d)) = best {
            used[j] = true;
            errors.push(d);
        }
        tracks.push(ObjectMatch {
            kind: kind_name(t.kind).into(),
            position_m: t.position_m,
            robots: t.robots.clone(),
            truth_id: best.map(|(j, _)| truth_objects[j].id),
            error_m: best.map(|(_, d)| d),
        });
    }
    let seen: std::collections::BTreeSet<u32> = engine
        .robots
        .iter()
        .flat_map(|r| r.seen_objects.keys().copied())
        .collect();
    let matched = errors.len();
    let objects = ObjectsReport {
        truth: truth_objects.len(),
        seen_by_camera: seen.len(),
        reported: engine.console.objects.len(),
        precision: (!tracks.is_empty()).then(|| matched as f64 / tracks.len() as f64),
        recall: if truth_objects.is_empty() {
            1.0
        } else {
            matched as f64 / truth_objects.len() as f64
        },
        mean_error_m: (!errors.is_empty())
            .then(|| errors.iter().sum::<f64>() / errors.len() as f64),
        tracks,
    };

    let global_common_fit = common_fit(&global_runs(engine), 60_000_000);
    let report = MissionReport {
        world: engine.site.name.clone(),
        robots: engine.config.robots,
        seed: engine.config.seed,
        sim_time_s: engine.now_ns() as f64 * 1e-9,
        tick_ms: engine.config.tick_ns as f64 * 1e-6,
        scenario: scenario_name,
        reachable_m2,
        seen_m2: all.seen_area_m2,
        coverage: all.fraction,
        kq_m2_per_m: coverage_index_kq(all.seen_area_m2, &driven),
        per_robot,
        global_common_fit,
        objects,
        traffic: engine
            .net
            .stats()
            .iter()
            .map(|(k, v)| ((*k).to_owned(), *v))
            .collect(),
        console_poses: engine.console.poses.clone(),
        console_statuses: engine.console.statuses.clone(),
        console_statuses_with_links: engine.console.statuses_with_links.clone(),
        partitions: engine
            .net
            .partitions()
            .iter()
            .map(|(t, g)| PartitionChange {
                at_s: *t as f64 * 1e-9,
                groups: g.clone(),
            })
            .collect(),
        events: engine
            .events_applied
            .iter()
            .map(|(t, e)| (*t as f64 * 1e-9, e.clone()))
            .collect(),
        danger: DangerReport {
            zones: engine.site.marks.danger_zones.len(),
            marks: engine.marks.marks().len(),
            mark_messages: engine.marks.published,
            inside_s: engine
                .danger
                .iter()
                .map(|t| t.inside_ns as f64 * 1e-9)
                .sum(),
            entries: engine.danger.iter().map(|t| t.entries).sum(),
        },
        realtime: None,
        relays,
        compare_no_mesh: None,
    };
    Ok((
        report,
        Artifacts {
            local_maps,
            world_map,
        },
    ))
}

/// The report as pretty JSON (what `report.json` holds).
pub fn to_json(report: &MissionReport) -> anyhow::Result<String> {
    serde_json::to_string_pretty(report).context("serialise the report")
}

/// Writes `report.json`, `report.md`, `timing.json`, per-robot trajectories (estimate in
/// the local frame, truth in the world frame) and maps (local, and the world-frame union)
/// to `dir`.
pub fn write(
    dir: &Path,
    engine: &Engine,
    report: &MissionReport,
    artifacts: &Artifacts,
    timing: &impl Serialize,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    std::fs::write(dir.join("report.json"), to_json(report)?)
        .with_context(|| format!("write {}", dir.join("report.json").display()))?;
    std::fs::write(dir.join("report.md"), super::markdown::render(report))
        .with_context(|| format!("write {}", dir.join("report.md").display()))?;
    write_json(&dir.join("timing.json"), timing)?;
    for (r, map) in engine.robots.iter().zip(&artifacts.local_maps) {
        if let Some(n) = &r.node {
            let traj = n.mapping().slam().trajectory();
            let (stamps, poses): (Vec<u64>, Vec<Pose2>) = traj.into_iter().unzip();
            write_trajectory(
                &dir.join(format!("{}.estimate.txt", r.name)),
                &stamps,
                &poses,
            )?;
        }
        let (stamps, poses): (Vec<u64>, Vec<Pose2>) =
            r.truth.iter().map(|t| (t.stamp_ns, t.pose)).unzip();
        write_trajectory(&dir.join(format!("{}.truth.txt", r.name)), &stamps, &poses)?;
        if let Some(raster) = raster_of(map) {
            write_map_server(dir, &format!("{}.map", r.name), &raster)?;
            write_png(&dir.join(format!("{}.map.png", r.name)), &raster)?;
        }
    }
    write_map_server(dir, "world-map", &artifacts.world_map)?;
    write_png(&dir.join("world-map.png"), &artifacts.world_map)?;
    Ok(())
}
