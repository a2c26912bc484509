//! `meshslam-sim merge INPUT --relations FILE [--segments 3]`: a log cut into consecutive
//! segments, each run by its own `Slam` as a robot that starts at the identity (so the
//! robots' relative start poses are unknown), the segments' sub-maps merged by
//! `meshslam_slam::merge::MapMerger`, and the merged trajectory scored with the relation
//! metric next to the single-robot run over the whole log.

mod audit;
mod cache_file;
mod split;

pub use audit::{MatchCounts, MergeAudit, SegmentAudit};

pub use split::split_by_scans;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use meshslam_slam::Pose2;
use meshslam_slam::merge::{MapMerger, MergeOptions, RobotId, SubmapKey, robot_inputs};
use meshslam_slam::options::SlamOptions;
use meshslam_slam::pose_graph::diagonal_information;
use meshslam_slam::slam::Slam;

use crate::dataset::{self, EventOrder, ReadOptions, SensorEvent};
use crate::metrics::relations::{self, MeanStd, RelationReport, Stamped};
use crate::output;
use crate::slam_cmd::{json_options, raster_of, slam_options};

/// Arguments of the `merge` subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct MergeArgs {
    /// The log: a ROS 1 bag (.bag) or a CARMEN log (plain or .gz).
    pub input: PathBuf,
    /// Ground-truth relations (Kümmerle et al. 2009 format).
    #[arg(long)]
    pub relations: Option<PathBuf>,
    /// Output folder (default: out/<input stem>-merge).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Number of consecutive segments (robots).
    #[arg(long, default_value_t = 3)]
    pub segments: usize,
    /// Only the first N scans of the log.
    #[arg(long)]
    pub max_scans: Option<usize>,
    /// Inter-robot matches per merge update (the budget of one update call).
    #[arg(long, default_value_t = 256)]
    pub matches_per_update: usize,
    /// Match only sub-maps whose index is a multiple of this (1 = all).
    #[arg(long, default_value_t = 1)]
    pub submap_stride: u32,
    /// Skip the single-robot run over the whole log (no comparison).
    #[arg(long)]
    pub skip_single: bool,
    /// Largest gap between a relation stamp and a trajectory stamp that still matches, ms.
    #[arg(long, default_value_t = 10.0)]
    pub match_tolerance_ms: f64,
    #[arg(long, value_enum, default_value_t = EventOrder::Stamp)]
    pub order: EventOrder,
    /// Engine parameters (TOML), default: the shipped defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Merge parameters (JSON, `MergeOptions`; missing keys take the defaults).
    #[arg(long)]
    pub merge_config: Option<PathBuf>,
    /// Matching results by sub-map content: read when the file exists, written at the end.
    /// A re-run with the same segments and matching options skips the matching.
    #[arg(long)]
    pub match_cache: Option<PathBuf>,
}

impl MergeArgs {
    /// Defaults for an input (what the CLI gives without flags).
    #[must_use]
    pub fn new(input: PathBuf) -> Self {
        Self {
            input,
            relations: None,
            out: None,
            segments: 3,
            max_scans: None,
            matches_per_update: 256,
            submap_stride: 1,
            skip_single: false,
            match_tolerance_ms: 10.0,
            order: EventOrder::Stamp,
            config: None,
            seed: 0,
            merge_config: None,
            match_cache: None,
        }
    }
}

/// One segment's robot.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RobotReport {
    pub robot: u32,
    pub scans: usize,
    pub submaps: usize,
    /// Whether the robot ended in the main component (expressed in the global frame).
    pub connected: bool,
    /// `world_from_robot_frame` found by the merge (x, y, θ).
    pub world_from_robot: Option<[f64; 3]>,
    pub slam_wall_s: f64,
    /// The segment's own trajectory scored on the relations within it (the robot alone).
    pub alone: Option<RelationReport>,
    /// The merged trajectory scored on the same relations (within the segment).
    pub merged_within: Option<RelationReport>,
}

/// What one run produced, also written as `metrics.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MergeRunReport {
    pub input: PathBuf,
    pub scans: usize,
    pub segments: usize,
    pub robots: Vec<RobotReport>,
    pub single: Option<RelationReport>,
    pub merged: Option<RelationReport>,
    /// Mean translational error of the relations whose two stamps fall in different
    /// segments (they measure the alignment the merge found), m.
    pub merged_cross_segment_translation_m: Option<MeanStd>,
    pub merged_cross_segment_relations: usize,
    /// merged / single mean translational error.
    pub ratio_translation: Option<f64>,
    pub pairs_tried: u64,
    /// Of those, answered by `--match-cache`.
    pub pairs_from_cache: u64,
    pub matches_found: u64,
    pub accepted: usize,
    pub rejected_by_consistency: usize,
    pub rejected_by_graph: usize,
    pub version_number: u64,
    pub version_digest: String,
    pub single_wall_s: f64,
    pub segments_wall_s: f64,
    pub merge_wall_s: f64,
    pub merger_bytes: usize,
    /// The merge against the single-robot run (with the single run only; also `audit.json`).
    #[serde(skip)]
    pub audit: Option<MergeAudit>,
    pub out_dir: PathBuf,
}

fn feed(slam: &mut Slam, events: &[SensorEvent]) {
    for event in events {
        match event {
            SensorEvent::Odometry(o) => slam.add_odometry(o),
            SensorEvent::Gyro(g) => slam.add_gyro(g),
            SensorEvent::Sonar(s) => slam.add_sonar(s),
            SensorEvent::Laser(l) => slam.add_scan(l),
        }
    }
    slam.finish();
}

fn score(
    relations: Option<&[relations::Relation]>,
    stamps_ns: &[u64],
    poses: &[Pose2],
    tolerance_ns: u64,
) -> Option<RelationReport> {
    relations.map(|r| relations::evaluate(Stamped { stamps_ns, poses }, r, tolerance_ns))
}

/// Runs the command.
///
/// # Errors
/// Unreadable input or relations, a log without scans, merge errors, unwritable outputs.
pub fn run(args: &MergeArgs) -> anyhow::Result<MergeRunReport> {
    anyhow::ensure!(args.segments >= 1, "--segments must be >= 1");
    let out_dir = args.out.clone().unwrap_or_else(|| {
        let mut d = crate::slam_cmd::default_out_dir(&args.input).into_os_string();
        d.push("-merge");
        PathBuf::from(d)
    });
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    let relations = match &args.relations {
        Some(p) => Some(relations::read_relations(p)?),
        None => None,
    };
    let mut log = dataset::read_log(
        &args.input,
        ReadOptions {
            skip_malformed: false,
            order: args.order,
        },
    )?;
    if let Some(n) = args.max_scans {
        log.truncate_to_scans(n);
    }
    anyhow::ensure!(
        log.meta.num_scans >= args.segments,
        "{}: {} scans cannot make {} segments",
        args.input.display(),
        log.meta.num_scans,
        args.segments
    );
    let options: SlamOptions = slam_options(args.config.as_deref())?;
    let tolerance_ns = (args.match_tolerance_ms.max(0.0) * 1e6) as u64;

    // The single robot over the whole log.
    let started = Instant::now();
    let (single, single_poses) = if args.skip_single {
        (None, None)
    } else {
        let mut slam = Slam::new(options.clone(), args.seed);
        feed(&mut slam, &log.events);
        let poses: Vec<Pose2> = slam.trajectory().into_iter().map(|(_, p)| p).collect();
        let report = score(
            relations.as_deref(),
            &log.scan_stamps_ns,
            &poses,
            tolerance_ns,
        );
        (report, Some(poses))
    };
    let single_wall_s = started.elapsed().as_secs_f64();

    // One robot per segment, each starting at the identity.
    let started = Instant::now();
    let parts = split_by_scans(&log.events, args.segments);
    let mut robots = Vec::with_capacity(parts.len());
    let mut stamp_offset = 0usize;
    for (k, events) in parts.iter().enumerate() {
        let t = Instant::now();
        let mut slam = Slam::new(options.clone(), args.seed.wrapping_add(k as u64));
        feed(&mut slam, events);
        let trajectory: Vec<Pose2> = slam.trajectory().into_iter().map(|(_, p)| p).collect();
        let stamps = log.scan_stamps_ns[stamp_offset..stamp_offset + trajectory.len()].to_vec();
        stamp_offset += trajectory.len();
        robots.push((slam, trajectory, stamps, t.elapsed().as_secs_f64()));
    }
    let segments_wall_s = started.elapsed().as_secs_f64();

    // The merge.
    let started = Instant::now();
    let mut merge_options: MergeOptions =
        json_options(args.merge_config.as_deref(), "merge options")?;
    if args.submap_stride > 1 {
        merge_options.matching.submap_stride = args.submap_stride;
    }
    let mut merger = MapMerger::new(merge_options)?;
    if let Some(path) = &args.match_cache {
        match cache_file::read(path)? {
            Some(cache) => {
                let pairs = cache.results.len();
                if merger.preload_match_cache(cache) {
                    tracing::info!(pairs, file = %path.display(), "match cache loaded");
                } else {
                    tracing::warn!(
                        file = %path.display(),
                        "match cache found with other matching options: not used"
                    );
                    merger.keep_match_cache();
                }
            }
            None => merger.keep_match_cache(),
        }
    }
    let g = &options.global;
    let chain_information = diagonal_information(
        g.loop_closure.translation_weight,
        g.loop_closure.rotation_weight,
    );
    for (k, (slam, _, _, _)) in robots.iter().enumerate() {
        let (submaps, chain) = robot_inputs(RobotId(k as u32), &slam.submaps(), chain_information);
        for s in submaps {
            merger.add_submap(s)?;
        }
        for c in chain {
            merger.add_intra_constraint(c)?;
        }
    }
    loop {
        let u = merger.update(args.matches_per_update.max(1))?;
        tracing::info!(
            tried = u.pairs_tried,
            found = u.matches_found,
            pending = u.pairs_pending,
            "merge update"
        );
        if u.pairs_pending == 0 {
            break;
        }
    }
    let merge_wall_s = started.elapsed().as_secs_f64();
    if let (Some(path), Some(cache)) = (&args.match_cache, merger.match_cache()) {
        cache_file::write(path, cache)?;
    }

    // The merged trajectory: every node through the correction of the sub-map its scan
    // went into (the nearest corrected sub-map when that one is not in the merge).
    let main = merger.main_anchor();
    // Where the merge put each robot of the main component (`world_from_robot`).
    let placed: BTreeMap<RobotId, Pose2> = (0..robots.len())
        .filter_map(|k| {
            let robot = RobotId(k as u32);
            merger
                .world_from_robot(robot)
                .filter(|(anchor, _)| Some(*anchor) == main)
                .map(|(_, p)| (robot, p))
        })
        .collect();
    let mut stamps_ns = Vec::new();
    let mut poses = Vec::new();
    let mut segment_of = Vec::new();
    let mut robot_reports = Vec::new();
    for (k, (slam, trajectory, stamps, wall)) in robots.iter().enumerate() {
        let robot = RobotId(k as u32);
        let corrections: BTreeMap<_, (Pose2, Pose2)> = slam
            .submaps()
            .iter()
            .filter(|(s, _)| s.finished)
            .filter_map(|(s, robot_from_submap)| {
                let key = SubmapKey { robot, index: s.id };
                if merger.anchor_of().get(&key).copied() != main {
                    return None;
                }
                let world = merger.world_from_submap().get(&key)?;
                Some((
                    s.id,
                    (*robot_from_submap, *world * robot_from_submap.inverse()),
                ))
            })
            .collect();
        let connected = !corrections.is_empty();
        let node_submaps = slam.trajectory_submaps();
        let first_merged = poses.len();
        for ((stamp, pose), submap) in stamps.iter().zip(trajectory).zip(&node_submaps) {
            let own = submap.and_then(|s| corrections.get(&s)).map(|c| c.1);
            let correction = own.unwrap_or_else(|| {
                corrections
                    .values()
                    .min_by(|a, b| {
                        let da = a.0.between(pose).translation_norm_m();
                        let db = b.0.between(pose).translation_norm_m();
                        da.total_cmp(&db)
                    })
                    .map_or(Pose2::IDENTITY, |c| c.1)
            });
            stamps_ns.push(*stamp);
            poses.push(correction * *pose);
            segment_of.push((*stamp, k));
        }
        robot_reports.push(RobotReport {
            robot: robot.0,
            scans: trajectory.len(),
            submaps: slam.submaps().iter().filter(|(s, _)| s.finished).count(),
            connected,
            world_from_robot: placed.get(&robot).map(|p| [p.x_m, p.y_m, p.theta_rad]),
            slam_wall_s: *wall,
            alone: score(relations.as_deref(), stamps, trajectory, tolerance_ns),
            merged_within: score(
                relations.as_deref(),
                stamps,
                &poses[first_merged..],
                tolerance_ns,
            ),
        });
    }
    let merged = score(relations.as_deref(), &stamps_ns, &poses, tolerance_ns);
    let (cross, cross_n) = match &merged {
        Some(report) => {
            let segment = |t: u64| {
                segment_of
                    .iter()
                    .min_by_key(|(s, _)| s.abs_diff(t))
                    .map(|(_, k)| *k)
            };
            let t: Vec<f64> = report
                .errors
                .iter()
                .filter(|e| segment(e.t1_ns) != segment(e.t2_ns))
                .map(|e| e.translation_m())
                .collect();
            let n = t.len();
            ((n > 0).then(|| MeanStd::of(&t)), n)
        }
        None => (None, 0),
    };
    let ratio_translation = match (&single, &merged) {
        (Some(s), Some(m)) if s.translation_m.mean > 0.0 => {
            Some(m.translation_m.mean / s.translation_m.mean)
        }
        _ => None,
    };

    output::trajectory::write_trajectory(&out_dir.join("trajectory.txt"), &stamps_ns, &poses)?;
    if let Some(raster) = raster_of(&merger.render_main(options.local.resolution_m)) {
        output::map::write_map_server(&out_dir, "map", &raster)?;
        output::map::write_png(&out_dir.join("map.png"), &raster)?;
    }
    let audit = single_poses.as_deref().map(|single| {
        let mut first_scan = 0;
        let inputs: Vec<audit::SegmentInput<'_>> = robots
            .iter()
            .enumerate()
            .map(|(k, (slam, trajectory, _, _))| {
                let input = audit::SegmentInput {
                    robot: RobotId(k as u32),
                    first_scan,
                    trajectory,
                    robot_from_submap: slam
                        .submaps()
                        .iter()
                        .filter(|(s, _)| s.finished)
                        .map(|(s, p)| (s.id.0, *p))
                        .collect(),
                };
                first_scan += trajectory.len();
                input
            })
            .collect();
        audit::audit(single, &inputs, &merger.inter_constraints(), &placed)
    });
    if let Some(a) = &audit {
        output::metrics_json::write_json(&out_dir.join("audit.json"), a)?;
    }
    let stats = merger.stats();
    let report = MergeRunReport {
        input: args.input.clone(),
        scans: log.meta.num_scans,
        segments: args.segments,
        robots: robot_reports,
        single,
        merged,
        merged_cross_segment_translation_m: cross,
        merged_cross_segment_relations: cross_n,
        ratio_translation,
        pairs_tried: stats.pairs_tried,
        pairs_from_cache: stats.pairs_from_cache,
        matches_found: stats.matches_found,
        accepted: stats.accepted,
        rejected_by_consistency: stats.rejected_by_consistency,
        rejected_by_graph: stats.rejected_by_graph,
        version_number: merger.version().number,
        version_digest: merger.version().digest_hex(),
        single_wall_s,
        segments_wall_s,
        merge_wall_s,
        merger_bytes: stats.matcher_bytes,
        audit,
        out_dir: out_dir.clone(),
    };
    output::metrics_json::write_json(&out_dir.join("metrics.json"), &report)?;
    Ok(report)
}

/// Prints the end-of-run summary to stdout.
pub fn print_summary(r: &MergeRunReport) {
    println!(
        "merge of {} in {} segments ({} scans)",
        r.input.display(),
        r.segments,
        r.scans
    );
    for robot in &r.robots {
        println!(
            "  robot {}: {} scans, {} sub-maps, connected {}, world_from_robot {:?}",
            robot.robot, robot.scans, robot.submaps, robot.connected, robot.world_from_robot
        );
        if let (Some(alone), Some(merged)) = (&robot.alone, &robot.merged_within) {
            println!(
                "    its {} relations: alone {:.4} m, merged {:.4} m",
                alone.matched, alone.translation_m.mean, merged.translation_m.mean
            );
        }
    }
    if let Some(a) = &r.audit {
        for s in &a.segments {
            println!(
                "  segment {} against the single run: shape rmse {:.3} m, placement error {:?} m / {:?}°",
                s.robot, s.fit.rmse_m, s.alignment_error_m, s.alignment_error_deg
            );
        }
        let c = &a.counts;
        println!(
            "  matches against the single run (wrong beyond {} m / {:.1}°): accepted {} right + {} wrong, rejected {} right + {} wrong; median error of the right accepted {:?} m",
            a.wrong_translation_m,
            a.wrong_rotation_deg,
            c.accepted_right,
            c.accepted_wrong,
            c.rejected_right,
            c.rejected_wrong,
            a.accepted_right_median_error_m
        );
    }
    println!(
        "  pairs tried {} ({} from the match cache), matches {}, accepted {}, rejected by consistency {}, by graph {}",
        r.pairs_tried,
        r.pairs_from_cache,
        r.matches_found,
        r.accepted,
        r.rejected_by_consistency,
        r.rejected_by_graph
    );
    let show = |name: &str, rep: &Option<RelationReport>| {
        if let Some(rep) = rep {
            println!(
                "  {name}: {} of {} relations, translation {:.4} ± {:.4} m, rotation {:.3} ± {:.3}°",
                rep.matched,
                rep.relations,
                rep.translation_m.mean,
                rep.translation_m.std,
                rep.rotation_deg.mean,
                rep.rotation_deg.std
            );
        }
    };
    show("single robot", &r.single);
    show("merged", &r.merged);
    if let Some(c) = &r.merged_cross_segment_translation_m {
        println!(
            "  cross-segment relations: {} at {:.4} ± {:.4} m",
            r.merged_cross_segment_relations, c.mean, c.std
        );
    }
    if let Some(ratio) = r.ratio_translation {
        println!("  merged / single translation error: {ratio:.2}");
    }
    println!(
        "  wall: single {:.1} s, segments {:.1} s, merge {:.1} s; digest {} (v{})",
        r.single_wall_s, r.segments_wall_s, r.merge_wall_s, r.version_digest, r.version_number
    );
}
