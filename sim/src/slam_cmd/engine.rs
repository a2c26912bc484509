//! Runs the real engine, `meshslam_slam::slam::Slam`, over a log.

use meshslam_slam::grid::OccupancyGrid;
use meshslam_slam::options::SlamOptions;
use meshslam_slam::slam::Slam;

use super::TrajectoryResult;
use crate::dataset::{SensorEvent, SensorLog};
use crate::output::map::MapRaster;

/// What the engine produced besides the trajectory.
#[derive(Debug)]
pub(super) struct EngineRun {
    pub trajectory: TrajectoryResult,
    pub map: Option<MapRaster>,
    pub stats: serde_json::Value,
}

/// Feeds every event in order, finishes, and collects trajectory, map and counters.
pub(super) fn run(
    log: &SensorLog,
    options: SlamOptions,
    seed: u64,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<EngineRun> {
    let resolution_m = options.local.resolution_m;
    let mut slam = Slam::new(options, seed);
    for event in &log.events {
        match event {
            SensorEvent::Odometry(o) => slam.add_odometry(o),
            SensorEvent::Gyro(g) => slam.add_gyro(g),
            SensorEvent::Sonar(s) => slam.add_sonar(s),
            SensorEvent::Laser(l) => {
                slam.add_scan(l);
                bar.inc(1);
            }
        }
    }
    slam.finish();
    let (engine_stamps_ns, poses): (Vec<u64>, Vec<_>) = slam.trajectory().into_iter().unzip();
    anyhow::ensure!(
        poses.len() == log.meta.num_scans,
        "engine returned {} poses for {} scans",
        poses.len(),
        log.meta.num_scans
    );
    // One node per scan, in input order: the engine saw repaired stamps, the outputs carry
    // the log's own.
    let input_stamps: Vec<u64> = log.scans().map(|s| s.stamp_ns).collect();
    anyhow::ensure!(
        engine_stamps_ns == input_stamps,
        "engine trajectory is not one node per scan in input order"
    );
    let stamps_ns = log.scan_stamps_ns.clone();
    let grid = slam.render_map(resolution_m);
    let s = slam.stats();
    let stats = serde_json::json!({
        "nodes": s.nodes,
        "inserted_nodes": s.inserted_nodes,
        "finished_submaps": s.finished_submaps,
        "loop_closures_tried": s.loop_closures_tried,
        "loop_closures_accepted": s.loop_closures_accepted,
        "loop_closures_rejected": s.loop_closures_rejected,
        "optimizations": s.optimizations,
        "solver_iterations": s.solver_iterations,
        "matcher_bytes": s.matcher_bytes,
        "implausible_odometry_steps": s.implausible_odometry_steps,
    });
    Ok(EngineRun {
        trajectory: TrajectoryResult { stamps_ns, poses },
        map: raster_of(&grid),
        stats,
    })
}

/// The grid's known cells as a raster (`None` when nothing was mapped).
#[must_use]
pub fn raster_of(grid: &OccupancyGrid) -> Option<MapRaster> {
    let b = grid.bounds();
    if b.is_empty() {
        return None;
    }
    let (width, height) = (b.width() as usize, b.height() as usize);
    let mut probability = Vec::with_capacity(width * height);
    for y in b.min.y..=b.max.y {
        for x in b.min.x..=b.max.x {
            let cell = meshslam_slam::grid::CellIndex::new(x, y);
            probability.push(grid.is_known(cell).then(|| grid.probability(cell)));
        }
    }
    let res = grid.resolution_m();
    Some(MapRaster {
        resolution_m: res,
        origin_x_m: f64::from(b.min.x) * res,
        origin_y_m: f64::from(b.min.y) * res,
        width,
        height,
        probability,
    })
}
