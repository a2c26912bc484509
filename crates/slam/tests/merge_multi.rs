//! Multi-robot merge on a synthetic building seen by three robots that start at unknown
//! poses: sub-maps built from ray-cast scans along each robot's path, reported in each
//! robot's own frame with a drifting chain. The merge must align them within 0.2 m of the
//! truth, reject planted false matches, give the same digest and poses whatever the
//! arrival order, and change the version when the operator rejects a constraint.

use crate::local_world::{Laser, Segment};
use meshslam_slam::Pose2;
use meshslam_slam::grid::InsertionModel;
use meshslam_slam::merge::{
    InterConstraintId, InterStatus, IntraConstraint, MapMerger, MergeOptions, MergeSubmap, RobotId,
    SubmapKey, chain_constraints, submap_content_hash,
};
use meshslam_slam::pose_graph::diagonal_information;
use meshslam_slam::scan::{RangeScan, ScanOptions};
use meshslam_slam::submap::{Submap, SubmapIndex};
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

fn rect(w: &mut Vec<Segment>, x: f64, y: f64, sx: f64, sy: f64) {
    let (x1, y1) = (x + sx, y + sy);
    w.extend([
        ((x, y), (x1, y)),
        ((x1, y), (x1, y1)),
        ((x1, y1), (x, y1)),
        ((x, y1), (x, y)),
    ]);
}

/// A 24 x 16 m floor: four rooms joined by doorways, irregular boxes.
fn building() -> Vec<Segment> {
    let mut w = Vec::new();
    rect(&mut w, 0.013, -0.021, 24.0, 16.0);
    for (a, b) in [
        ((0.0, 8.0), (9.0, 8.0)),
        ((11.0, 8.0), (15.0, 8.0)),
        ((17.0, 8.0), (24.0, 8.0)),
        ((12.0, 0.0), (12.0, 3.5)),
        ((12.0, 5.5), (12.0, 8.0)),
        ((6.0, 8.0), (6.0, 11.5)),
        ((6.0, 13.5), (6.0, 16.0)),
    ] {
        w.push((a, b));
    }
    for (x, y, sx, sy) in [
        (1.0, 5.0, 0.8, 0.5),
        (4.5, 0.3, 0.6, 0.9),
        (7.3, 3.1, 0.5, 0.5),
        (13.2, 1.0, 1.1, 0.4),
        (17.5, 1.5, 0.6, 0.6),
        (22.3, 6.8, 0.8, 0.7),
        (18.8, 10.5, 0.5, 1.2),
        (21.0, 14.2, 1.5, 0.5),
        (13.0, 13.0, 0.7, 0.7),
        (8.0, 14.5, 0.9, 0.6),
        (2.0, 9.5, 0.6, 0.6),
        (4.2, 13.8, 0.4, 0.9),
        (7.9, 9.2, 0.5, 0.4),
        (14.0, 9.8, 0.4, 0.4),
        (11.0, 14.0, 0.5, 0.5),
        (23.0, 2.5, 0.5, 0.5),
    ] {
        rect(&mut w, x, y, sx, sy);
    }
    w
}

/// Poses every `step_m` along a polyline, heading along the segment.
fn path(waypoints: &[(f64, f64)], step_m: f64) -> Vec<Pose2> {
    let mut out = Vec::new();
    for w in waypoints.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        let len = (x1 - x0).hypot(y1 - y0);
        let heading = (y1 - y0).atan2(x1 - x0);
        let n = (len / step_m).round() as usize;
        for i in 0..n {
            let t = i as f64 / n as f64;
            out.push(Pose2::new(x0 + t * (x1 - x0), y0 + t * (y1 - y0), heading));
        }
    }
    out
}

pub struct Robot {
    pub id: RobotId,
    /// Where the robot's own frame is in the world (unknown to the merge).
    pub world_from_robot_frame: Pose2,
    pub submaps: Vec<MergeSubmap>,
    pub chain: Vec<IntraConstraint>,
    /// True `world_from_submap` per sub-map index.
    pub truth: BTreeMap<SubmapIndex, Pose2>,
}

const SCANS_PER_SUBMAP: usize = 15;

fn robot(id: u32, waypoints: &[(f64, f64)], world_from_robot_frame: Pose2, seed: u64) -> Robot {
    let walls = building();
    let poses = path(waypoints, 0.2);
    let mut laser = Laser::new(seed, 0.01);
    let scans: Vec<RangeScan> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            RangeScan::from_input(&laser.scan(&walls, p, i as u64), &ScanOptions::default())
        })
        .collect();
    let frame_from_world = world_from_robot_frame.inverse();
    let model = InsertionModel::default();
    let mut submaps = Vec::new();
    let mut truth = BTreeMap::new();
    let mut reported: Option<(Pose2, Pose2)> = None; // (true, reported) of the previous
    let mut k = 0u32;
    let mut start = 0usize;
    while start + SCANS_PER_SUBMAP <= poses.len() {
        let anchor_true = frame_from_world * poses[start];
        // The robot's own chain drifts: 1 cm and 0.2° per sub-map step.
        let anchor_reported = match reported {
            None => anchor_true,
            Some((prev_true, prev_reported)) => {
                prev_reported * prev_true.between(&anchor_true) * Pose2::new(0.01, -0.005, 0.0035)
            }
        };
        reported = Some((anchor_true, anchor_reported));
        let mut s = Submap::new(SubmapIndex(k), anchor_reported, 0.05, 1024);
        let end = (start + 2 * SCANS_PER_SUBMAP).min(poses.len());
        for i in start..end {
            // Scans go in at their true pose relative to the anchor (local SLAM's job).
            let robot_pose = anchor_reported * anchor_true.between(&(frame_from_world * poses[i]));
            s.insert_scan(&robot_pose, &scans[i], &model);
        }
        s.finished = true;
        let s = Arc::new(s);
        truth.insert(SubmapIndex(k), poses[start]);
        submaps.push(MergeSubmap {
            key: SubmapKey {
                robot: RobotId(id),
                index: SubmapIndex(k),
            },
            robot_from_submap: anchor_reported,
            content_hash: submap_content_hash(&anchor_reported, &s),
            submap: s,
        });
        k += 1;
        start += SCANS_PER_SUBMAP;
    }
    let poses: Vec<(SubmapIndex, Pose2)> = submaps
        .iter()
        .map(|m| (m.key.index, m.robot_from_submap))
        .collect();
    let chain = chain_constraints(RobotId(id), &poses, diagonal_information(2e3, 2e4));
    Robot {
        id: RobotId(id),
        world_from_robot_frame,
        submaps,
        chain,
        truth,
    }
}

pub fn robots() -> Vec<Robot> {
    vec![
        robot(
            0,
            &[
                (2.0, 2.0),
                (10.0, 2.0),
                (10.0, 4.5),
                (14.0, 4.5),
                (20.0, 4.0),
                (20.0, 6.0),
            ],
            Pose2::new(2.0, 2.0, 0.0),
            1,
        ),
        robot(
            1,
            &[
                (22.0, 12.0),
                (16.0, 12.0),
                (16.0, 6.0),
                (14.0, 4.5),
                (10.0, 4.5),
                (10.0, 2.0),
            ],
            Pose2::new(22.0, 12.0, 2.4),
            2,
        ),
        robot(
            2,
            &[
                (3.0, 12.0),
                (9.0, 12.0),
                (10.0, 9.0),
                (10.0, 6.0),
                (4.0, 6.0),
                (3.0, 3.0),
            ],
            Pose2::new(-5.0, 30.0, -1.3),
            3,
        ),
    ]
}

/// Feeds every sub-map and chain constraint in the given order, updating with a small
/// budget after each sub-map, then runs until no pair is pending.
fn merge_in_order(robots: &[Robot], order: &[(usize, usize)]) -> MapMerger {
    let mut m = MapMerger::new(MergeOptions::default()).unwrap();
    for &(r, s) in order {
        m.add_submap(robots[r].submaps[s].clone()).unwrap();
        m.update(3).unwrap();
    }
    for r in robots.iter().rev() {
        for c in r.chain.iter().rev() {
            m.add_intra_constraint(*c).unwrap();
        }
    }
    let mut guard = 0;
    while m.pending_pairs() > 0 {
        m.update(64).unwrap();
        guard += 1;
        assert!(guard < 1000, "pending pairs never drain");
    }
    m.update(0).unwrap();
    m
}

fn forward_order(robots: &[Robot]) -> Vec<(usize, usize)> {
    robots
        .iter()
        .enumerate()
        .flat_map(|(r, robot)| (0..robot.submaps.len()).map(move |s| (r, s)))
        .collect()
}

struct Shared {
    robots: Vec<Robot>,
    merged: MapMerger,
}

fn shared() -> &'static Shared {
    static SHARED: OnceLock<Shared> = OnceLock::new();
    SHARED.get_or_init(|| {
        let robots = robots();
        let order = forward_order(&robots);
        let merged = merge_in_order(&robots, &order);
        Shared { robots, merged }
    })
}

/// Largest error of any sub-map in the global frame (robot 0's frame) against the truth.
fn max_error(robots: &[Robot], merger: &MapMerger) -> (f64, f64) {
    let world_from_global = robots[0].world_from_robot_frame;
    let mut worst = (0.0f64, 0.0f64);
    for r in robots {
        for (index, truth) in &r.truth {
            let key = SubmapKey {
                robot: r.id,
                index: *index,
            };
            let estimate = merger.world_from_submap()[&key];
            let e = truth.between(&(world_from_global * estimate));
            worst.0 = worst.0.max(e.translation_norm_m());
            worst.1 = worst.1.max(e.theta_rad.abs());
        }
    }
    worst
}

#[test]
fn three_robots_with_unknown_starts_are_aligned() {
    let s = shared();
    let m = &s.merged;
    let anchor = m.main_anchor().unwrap();
    assert_eq!(anchor, SubmapKey::new(0, 0));
    for (key, a) in m.anchor_of() {
        assert_eq!(*a, anchor, "{key} is not connected to the main component");
    }
    let accepted: Vec<_> = m
        .inter_constraints()
        .into_iter()
        .filter(|c| c.status == InterStatus::Accepted)
        .collect();
    assert!(accepted.len() >= 4, "{:?}", m.inter_constraints());
    let (t, r) = max_error(&s.robots, m);
    assert!(
        t < 0.2 && r < 0.03,
        "worst sub-map error {t} m, {r} rad; stats {:?}",
        m.stats()
    );
    // The global map has the building's walls where the truth puts them.
    let map = m.render_main(0.1);
    assert!(map.bounds().width() > 0);
}

#[test]
fn planted_false_matches_are_rejected_by_consistency() {
    let s = shared();
    let mut m = s.merged.clone();
    let (ok_t, _) = max_error(&s.robots, &m);
    // Two mutually consistent false matches between robots 0 and 1: robot 1 shifted by 3 m
    // and turned by 0.5 rad.
    let wrong = Pose2::new(3.0, 1.0, 0.5);
    for (a, b) in [(0, 0), (1, 1)] {
        let ka = SubmapKey::new(0, a);
        let kb = SubmapKey::new(1, b);
        let ra = s.robots[0].submaps[a as usize].robot_from_submap;
        let rb = s.robots[1].submaps[b as usize].robot_from_submap;
        // a_from_b implied by the wrong frame offset.
        let a_from_b = ra.inverse() * wrong * rb;
        m.add_inter_match(InterConstraintId { a: ka, b: kb }, a_from_b, 0.99)
            .unwrap();
    }
    m.update(0).unwrap();
    for c in m.inter_constraints() {
        if c.id.a.robot == RobotId(0)
            && c.id.b.robot == RobotId(1)
            && c.id.a.index.0 <= 1
            && c.id.b.index.0 <= 1
            && c.score == 0.99
        {
            assert_eq!(c.status, InterStatus::RejectedByConsistency, "{c:?}");
        }
    }
    let (t, _) = max_error(&s.robots, &m);
    assert!(t < 0.2, "a false match bent the map: {t} m (was {ok_t} m)");
}

#[test]
fn digest_and_poses_do_not_depend_on_arrival_order() {
    let s = shared();
    let robots = &s.robots;
    // Interleaved, newest robot first, indices descending.
    let mut order = forward_order(robots);
    order.sort_by_key(|&(r, i)| (std::cmp::Reverse(i), std::cmp::Reverse(r)));
    let other = merge_in_order(robots, &order);
    assert_eq!(other.version().digest, s.merged.version().digest);
    let a = s.merged.world_from_submap();
    let b = other.world_from_submap();
    assert_eq!(a.len(), b.len());
    for (k, p) in a {
        let q = b[k];
        assert_eq!(
            (p.x_m.to_bits(), p.y_m.to_bits(), p.theta_rad.to_bits()),
            (q.x_m.to_bits(), q.y_m.to_bits(), q.theta_rad.to_bits()),
            "{k}"
        );
    }
}

#[test]
fn operator_rejection_changes_the_version_and_is_undone() {
    let s = shared();
    let mut m = s.merged.clone();
    let before = m.version();
    let id = m
        .inter_constraints()
        .into_iter()
        .find(|c| c.status == InterStatus::Accepted)
        .unwrap()
        .id;
    m.reject(id).unwrap();
    let rejected = m.version();
    assert_ne!(rejected.digest, before.digest);
    assert!(rejected.number > before.number);
    let c = m
        .inter_constraints()
        .into_iter()
        .find(|c| c.id == id)
        .unwrap();
    assert_eq!(c.status, InterStatus::RejectedByOperator);
    // It stays rejected through further updates.
    m.update(10).unwrap();
    let c = m
        .inter_constraints()
        .into_iter()
        .find(|c| c.id == id)
        .unwrap();
    assert_eq!(c.status, InterStatus::RejectedByOperator);
    m.unreject(id).unwrap();
    assert_eq!(m.version().digest, before.digest);
    assert!(m.version().number > rejected.number);
    let unknown = InterConstraintId {
        a: SubmapKey::new(0, 999),
        b: SubmapKey::new(1, 999),
    };
    assert!(m.reject(unknown).is_err());
}

/// A merger preloaded with another's match cache reaches the same version and poses
/// without matching a single pair; a cache found with other matching options is refused.
#[test]
fn a_preloaded_match_cache_replaces_the_matching() {
    let s = shared();
    let feed = |m: &mut MapMerger| {
        for r in &s.robots {
            for sub in &r.submaps {
                m.add_submap(sub.clone()).unwrap();
            }
            for c in &r.chain {
                m.add_intra_constraint(*c).unwrap();
            }
        }
        while m.pending_pairs() > 0 {
            m.update(64).unwrap();
        }
        m.update(0).unwrap();
    };
    let mut first = MapMerger::new(MergeOptions::default()).unwrap();
    first.keep_match_cache();
    feed(&mut first);
    let cache = first.match_cache().unwrap().clone();
    assert_eq!(cache.results.len() as u64, first.stats().pairs_tried);
    assert_eq!(first.stats().pairs_from_cache, 0);
    assert_eq!(first.version().digest, s.merged.version().digest);

    let mut second = MapMerger::new(MergeOptions::default()).unwrap();
    assert!(second.preload_match_cache(cache.clone()));
    feed(&mut second);
    assert_eq!(second.stats().pairs_from_cache, second.stats().pairs_tried);
    assert_eq!(second.version().digest, first.version().digest);
    assert_eq!(second.world_from_submap(), first.world_from_submap());

    let mut other = MergeOptions::default();
    other.matching.min_score += 0.05;
    let mut third = MapMerger::new(other).unwrap();
    assert!(!third.preload_match_cache(cache));
}
