//! Local SLAM on the robot's own sensors: the robot's pose in its local map frame, its
//! local map, and the sub-maps it has finished (immutable: what robots share).

use std::sync::Arc;

use meshslam_slam::Pose2;
use meshslam_slam::grid::OccupancyGrid;
use meshslam_slam::options::SlamOptions;
use meshslam_slam::render::RenderCache;
use meshslam_slam::sensor::{GyroInput, LaserScanInput, OdometryInput, SonarInput};
use meshslam_slam::slam::Slam;
use meshslam_slam::submap::Submap;
use meshslam_wire::{Frame, PoseEstimate};

/// See the module docs.
#[derive(Debug)]
pub struct Mapping {
    slam: Slam,
    scans: u64,
    path_m: f64,
    last_odom: Option<Pose2>,
}

impl Mapping {
    pub fn new(options: SlamOptions, seed: u64) -> Self {
        Self {
            slam: Slam::new(options, seed),
            scans: 0,
            path_m: 0.0,
            last_odom: None,
        }
    }

    pub fn add_odometry(&mut self, odom: &OdometryInput) {
        if let Some(last) = self.last_odom {
            self.path_m += last.between(&odom.odom_from_robot).translation_norm_m();
        }
        self.last_odom = Some(odom.odom_from_robot);
        self.slam.add_odometry(odom);
    }

    pub fn add_gyro(&mut self, gyro: &GyroInput) {
        self.slam.add_gyro(gyro);
    }

    pub fn add_sonar(&mut self, sonar: &SonarInput) {
        self.slam.add_sonar(sonar);
    }

    pub fn add_scan(&mut self, scan: &LaserScanInput) {
        self.scans += 1;
        self.slam.add_scan(scan);
    }

    /// Scans fed so far.
    pub fn scans(&self) -> u64 {
        self.scans
    }

    /// Distance driven according to odometry.
    pub fn path_m(&self) -> f64 {
        self.path_m
    }

    /// The engine itself (trajectory, statistics).
    pub fn slam(&self) -> &Slam {
        &self.slam
    }

    /// The robot's current pose in its local map frame.
    pub fn local_from_robot(&self) -> Pose2 {
        self.slam.current_world_from_robot()
    }

    /// The store of the robot's own finished sub-maps: local SLAM keeps at most
    /// `budget_bytes` of finished grids in memory, the rest read back on demand.
    pub fn set_finished_archive(
        &mut self,
        archive: Arc<dyn meshslam_slam::slam::FinishedGridArchive>,
        budget_bytes: u64,
    ) {
        self.slam.set_finished_archive(archive, budget_bytes);
    }

    /// Finished sub-maps from index `first` on, with their optimised `local_from_submap`.
    pub fn finished_submaps_from(&self, first: u32) -> Vec<(Arc<Submap>, Pose2)> {
        self.slam
            .finished_submaps_from(meshslam_slam::submap::SubmapIndex(first))
    }

    /// Finished sub-maps with their optimised `local_from_submap`, in index order (every
    /// evicted one read back).
    pub fn finished_submaps(&self) -> Vec<(Arc<Submap>, Pose2)> {
        self.slam
            .submaps()
            .into_iter()
            .filter(|(s, _)| s.finished)
            .collect()
    }

    /// The local map rendered at `resolution_m` from every sub-map (finished and active).
    pub fn render(&self, resolution_m: f64) -> OccupancyGrid {
        self.slam.render_map(resolution_m)
    }

    /// [`Mapping::render`] through `cache` (only sub-maps finished or moved since the last
    /// call are drawn again; the same grid).
    pub fn render_cached(&self, cache: &mut RenderCache, resolution_m: f64) -> OccupancyGrid {
        self.slam.render_map_cached(cache, resolution_m)
    }

    /// The pose estimate to publish. Until the engine reports its marginals, the
    /// covariance is a stand-in that grows with the distance driven: 1 % of it (1 σ) in
    /// position, at least 2 cm.
    #[allow(clippy::cast_possible_truncation)]
    pub fn pose_estimate(&self, frame: Frame) -> Option<PoseEstimate> {
        if self.scans == 0 && self.last_odom.is_none() {
            return None;
        }
        let p = self.local_from_robot();
        let sigma_xy = (0.01 * self.path_m).max(0.02);
        let sigma_t = (0.002 * self.path_m).max(0.01);
        let var_xy = (sigma_xy * sigma_xy) as f32;
        let var_t = (sigma_t * sigma_t) as f32;
        Some(PoseEstimate {
            x_m: p.x_m as f32,
            y_m: p.y_m as f32,
            theta_rad: p.theta_rad as f32,
            covariance: [var_xy, 0.0, 0.0, var_xy, 0.0, var_t],
            frame,
        })
    }
}
