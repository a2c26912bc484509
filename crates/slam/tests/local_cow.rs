//! Copy-on-write: particle maps share the tiles nobody changed, so memory grows with what
//! changed, not with particle count × map size.

use crate::local_world::{DriftingOdometry, Laser, corridor, corridor_path};
use meshslam_slam::local_slam::{LocalSlam, LocalSlamOptions};
use std::collections::HashSet;

fn distinct_tiles(slam: &LocalSlam) -> usize {
    let mut ids = HashSet::new();
    for p in slam.particles() {
        for s in &p.submaps {
            ids.extend(s.grid.tile_ids());
        }
    }
    ids.len()
}

fn one_particle_tiles(slam: &LocalSlam) -> usize {
    slam.particles()[0]
        .submaps
        .iter()
        .map(|s| s.grid.num_tiles())
        .sum()
}

#[test]
fn particle_maps_share_unchanged_tiles() {
    let walls = corridor();
    let path = corridor_path(620);
    let mut laser = Laser::new(3, 0.01);
    let mut odom = DriftingOdometry::new(1.02, 0.005);
    let mut options = LocalSlamOptions::default();
    options.particles.num_particles = 30;
    options.submaps.num_range_data = 200;
    // Short rays: a scan touches a small part of the sub-map, as in a large building.
    options.scan.max_range_m = 4.0;
    options.scan.miss_range_m = 4.0;
    let mut slam = LocalSlam::new(options, 1);
    let mut checked = 0;
    let mut just_committed = false;
    for (i, truth) in path.iter().enumerate() {
        let stamp_ns = i as u64 * 100_000_000;
        slam.add_odometry(&odom.update(truth, stamp_ns));
        let before_ids: HashSet<usize> = if just_committed {
            slam.particles()[0]
                .submaps
                .iter()
                .flat_map(|s| s.grid.tile_ids())
                .collect()
        } else {
            HashSet::new()
        };
        let processed_before = slam.stats().processed_scans;
        let out = slam.add_scan(&laser.scan(&walls, truth, stamp_ns));
        if just_committed && slam.stats().processed_scans > processed_before {
            // One scan after a commit: each particle copied only the tiles that scan touched.
            let touched = slam
                .particles()
                .iter()
                .map(|p| {
                    p.submaps
                        .iter()
                        .flat_map(|s| s.grid.tile_ids())
                        .filter(|id| !before_ids.contains(id))
                        .count()
                })
                .max()
                .unwrap_or(0);
            let map = one_particle_tiles(&slam);
            let distinct = distinct_tiles(&slam);
            eprintln!(
                "after commit + 1 scan: map {map} tiles, touched {touched}, 30 particles hold {distinct} distinct tiles"
            );
            assert!(
                distinct <= map + 30 * touched,
                "{distinct} > {map} + 30·{touched}"
            );
            assert!(
                touched < map,
                "a scan touches part of the sub-maps ({touched} of {map} tiles)"
            );
            assert!(
                distinct < 30 * map * 3 / 4,
                "sharing: {distinct} distinct vs {map} per particle"
            );
            checked += 1;
            just_committed = false;
        }
        for s in &out.finished_submaps {
            // Finished sub-maps are kept frozen: compact, the same cells.
            assert!(s.grid.is_frozen());
            let mut live = s.grid.clone();
            live.thaw();
            assert!(
                s.grid.heap_bytes() * 3 < live.heap_bytes(),
                "frozen {} vs live {} bytes",
                s.grid.heap_bytes(),
                live.heap_bytes()
            );
            let mut cells = 0;
            s.grid.for_each_known(|c, l| {
                assert_eq!(live.log_odds(c).to_bits(), l.to_bits());
                assert_eq!(live.hit_mean_m(c), s.grid.hit_mean_m(c));
                cells += 1;
            });
            assert!(cells > 1000, "{cells} known cells");
        }
        if !out.finished_submaps.is_empty() {
            // Right after a commit every particle is a copy of the best: full sharing.
            assert_eq!(distinct_tiles(&slam), one_particle_tiles(&slam));
            just_committed = true;
        }
    }
    assert!(checked >= 2, "the run must include commits ({checked})");
}
