//! The scan matcher recovers known offsets on a synthetic room.

use crate::local_world::{Laser, room};
use meshslam_slam::Pose2;
use meshslam_slam::grid::{InsertionModel, OccupancyGrid};
use meshslam_slam::likelihood::ProbabilityView;
use meshslam_slam::matching::{MatchingOptions, match_scan};
use meshslam_slam::scan::{RangeScan, ScanOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn room_grid(laser: &mut Laser) -> OccupancyGrid {
    let walls = room();
    let mut g = OccupancyGrid::new(0.05);
    for (i, p) in [
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(-1.0, 1.0, 2.0),
        Pose2::new(2.0, -1.0, -2.3),
        Pose2::new(0.5, 2.0, 3.5),
    ]
    .iter()
    .enumerate()
    {
        let s = RangeScan::from_input(&laser.scan(&walls, p, i as u64), &ScanOptions::default());
        g.insert_scan(p, &s, &InsertionModel::default());
    }
    g
}

#[test]
fn matcher_recovers_known_offsets() {
    let mut laser = Laser::new(11, 0.01);
    let grid = room_grid(&mut laser);
    let view = ProbabilityView::new(&grid, 0.1);
    let walls = room();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let options = MatchingOptions::default();
    let mut worst: f64 = 0.0;
    for trial in 0..20 {
        let truth = Pose2::new(
            rng.random_range(-1.5..1.5),
            rng.random_range(-1.5..1.5),
            rng.random_range(-3.0..3.0),
        );
        let scan =
            RangeScan::from_input(&laser.scan(&walls, &truth, trial), &ScanOptions::default());
        let points = scan.thinned_hits(options.voxel_size_m);
        // Offset of up to 8 cm and 4.5°: inside the search window.
        let offset = Pose2::new(
            rng.random_range(-0.08..0.08),
            rng.random_range(-0.08..0.08),
            rng.random_range(-0.08..0.08),
        );
        let predicted = truth * offset;
        let m = match_scan(&view, &predicted, &points, &options);
        let e = truth.between(&m.grid_from_robot);
        assert!(
            e.translation_norm_m() < 0.02 && e.theta_rad.abs() < 0.01,
            "trial {trial}: truth {truth:?} offset {offset:?} error {e:?}"
        );
        worst = worst.max(e.translation_norm_m());
        assert!(m.score > 0.4, "score {}", m.score);
    }
    eprintln!("worst matcher error {worst:.4} m");
}

#[test]
fn matcher_does_not_move_a_correct_prediction_far() {
    let mut laser = Laser::new(12, 0.01);
    let grid = room_grid(&mut laser);
    let view = ProbabilityView::new(&grid, 0.1);
    let truth = Pose2::new(0.3, -0.4, 0.7);
    let scan = RangeScan::from_input(&laser.scan(&room(), &truth, 99), &ScanOptions::default());
    let m = match_scan(
        &view,
        &truth,
        &scan.thinned_hits(0.05),
        &MatchingOptions::default(),
    );
    assert!(truth.between(&m.grid_from_robot).translation_norm_m() < 0.015);
}
