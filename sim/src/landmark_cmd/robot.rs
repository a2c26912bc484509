//! One robot alone through the landmark filter, and its evaluation.

use std::io::Write as _;
use std::path::Path;
use std::time::Instant;

use anyhow::Context as _;
use meshslam_slam::Pose2;
use meshslam_slam::landmark::{
    FastSlam, LandmarkSlamOptions, PathPoint, RangeBearing, VelocityInput,
};
use serde::Serialize;

use crate::dataset::mrclam::{MrclamDataset, MrclamRobot, Subject};
use crate::metrics::ate::{self, AteReport, LandmarkErrorStats, StampedPose};
use crate::output;

/// Ground-truth samples farther apart than this are a gap, not interpolated.
pub const MAX_TRUTH_GAP_NS: u64 = 1_000_000_000;

/// Counts of what the measurement file held.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ObservationCounts {
    pub landmark: usize,
    /// Detections of other robots: unused in single-robot mode.
    pub robot: usize,
    /// Barcodes not in Barcodes.dat.
    pub unknown_barcode: usize,
    /// Before the first odometry record (the filter's start).
    pub before_start: usize,
    /// Rejected by the filter as invalid (too close, non-finite).
    pub invalid: u64,
}

/// Result of one robot.
#[derive(Debug, Clone, Serialize)]
pub struct RobotRun {
    pub robot: u32,
    pub start_stamp_s: f64,
    pub end_stamp_s: f64,
    pub observations: ObservationCounts,
    /// Final best particle's path (the filter's smoothed answer).
    pub filter: Option<AteReport>,
    /// Weighted mean of the particles right after each update (causal estimate).
    pub filter_online: Option<AteReport>,
    /// Dead reckoning of the velocity inputs from the same start pose.
    pub odometry: Option<AteReport>,
    pub landmarks_start_aligned: Option<LandmarkErrorStats>,
    pub landmarks_best_fit: Option<LandmarkErrorStats>,
    pub landmarks_mapped: usize,
    pub resamples: u64,
    /// Fraction of (particle, landmark observation) pairs beyond the Mahalanobis gate.
    pub gated_fraction: f64,
    /// Observation batches (camera frames with landmarks) and motion-only samplings.
    pub observation_batches: u64,
    pub motion_only_samples: u64,
    pub filter_wall_s: f64,
    #[serde(skip)]
    pub best_path: Vec<PathPoint>,
    #[serde(skip)]
    pub online_path: Vec<PathPoint>,
    #[serde(skip)]
    pub start_pose: Pose2,
    #[serde(skip)]
    pub landmarks: Vec<(u32, [f64; 2], u32)>,
}

fn stamped_map(points: &[PathPoint]) -> Vec<StampedPose> {
    points
        .iter()
        .map(|p| StampedPose {
            stamp_ns: p.stamp_ns,
            pose: p.map_from_robot,
        })
        .collect()
}

fn stamped_odometry(points: &[PathPoint], start: Pose2) -> Vec<StampedPose> {
    points
        .iter()
        .map(|p| StampedPose {
            stamp_ns: p.stamp_ns,
            pose: start * p.odom_from_robot,
        })
        .collect()
}

/// Runs the filter on `robot` alone, started at the ground-truth pose of its first
/// odometry stamp, and evaluates it.
///
/// # Errors
/// No odometry, no ground truth at the start, or a filter error.
pub fn run_robot(
    dataset: &MrclamDataset,
    robot: &MrclamRobot,
    options: &LandmarkSlamOptions,
    seed: u64,
) -> anyhow::Result<RobotRun> {
    let truth: Vec<StampedPose> = robot
        .groundtruth
        .iter()
        .map(|g| StampedPose {
            stamp_ns: g.stamp_ns,
            pose: g.world_from_robot,
        })
        .collect();
    let first = robot
        .odometry
        .first()
        .context("the odometry file has no records")?;
    let last_stamp = robot.odometry.last().map_or(first.stamp_ns, |r| r.stamp_ns);
    let start_pose = ate::interpolate(&truth, first.stamp_ns, MAX_TRUTH_GAP_NS)
        .context("no ground truth at the first odometry stamp (needed for the start pose)")?;
    let started = Instant::now();
    let mut slam = FastSlam::new(options.clone(), seed, first.stamp_ns, start_pose)?;
    let mut counts = ObservationCounts::default();
    let mut batch: Vec<RangeBearing> = Vec::new();
    let (odometry, measurements) = (&robot.odometry, &robot.measurements);
    let (mut i, mut j) = (0, 0);
    while i < odometry.len() || j < measurements.len() {
        let take_odometry = match (odometry.get(i), measurements.get(j)) {
            (Some(o), Some(m)) => o.stamp_ns <= m.stamp_ns,
            (Some(_), None) => true,
            _ => false,
        };
        if take_odometry {
            let o = &odometry[i];
            slam.add_velocity(&VelocityInput {
                stamp_ns: o.stamp_ns,
                v_mps: o.v_mps,
                omega_radps: o.omega_radps,
            })?;
            i += 1;
            continue;
        }
        // All detections of one camera frame (same stamp) form one batch.
        let stamp_ns = measurements[j].stamp_ns;
        batch.clear();
        while let Some(m) = measurements.get(j).filter(|m| m.stamp_ns == stamp_ns) {
            j += 1;
            if stamp_ns < first.stamp_ns {
                counts.before_start += 1;
                continue;
            }
            match dataset.subject(m.barcode) {
                Some(Subject::Landmark(subject)) => {
                    counts.landmark += 1;
                    batch.push(RangeBearing {
                        landmark_id: subject,
                        range_m: m.range_m,
                        bearing_rad: m.bearing_rad,
                    });
                }
                Some(Subject::Robot(_)) => counts.robot += 1,
                None => counts.unknown_barcode += 1,
            }
        }
        if !batch.is_empty() {
            slam.add_observations(stamp_ns, &batch)?;
        }
    }
    let filter_wall_s = started.elapsed().as_secs_f64();
    counts.invalid = slam.stats().observations_invalid;

    let best_path = slam.best_path();
    let online_path = slam.online_trajectory().to_vec();
    let filter = ate::ate_report(&stamped_map(&best_path), &truth, MAX_TRUTH_GAP_NS);
    let filter_online = ate::ate_report(&stamped_map(&online_path), &truth, MAX_TRUTH_GAP_NS);
    let odometry_report = ate::ate_report(
        &stamped_odometry(&best_path, start_pose),
        &truth,
        MAX_TRUTH_GAP_NS,
    );

    let landmarks: Vec<(u32, [f64; 2], u32)> = slam
        .landmarks()
        .iter()
        .map(|l| {
            (
                l.landmark_id,
                [l.estimate.mean_m.x, l.estimate.mean_m.y],
                l.estimate.num_observations,
            )
        })
        .collect();
    let estimated: Vec<(u32, [f64; 2])> = landmarks.iter().map(|(id, p, _)| (*id, *p)).collect();
    let truth_landmarks: Vec<(u32, [f64; 2])> = dataset
        .landmarks
        .iter()
        .map(|l| (l.subject, [l.x_m, l.y_m]))
        .collect();
    let fit = filter.map_or(Pose2::IDENTITY, |f| {
        let [x, y, t] = f.best_fit_transform;
        Pose2::new(x, y, t)
    });
    Ok(RobotRun {
        robot: robot.robot,
        start_stamp_s: first.stamp_ns as f64 * 1e-9,
        end_stamp_s: last_stamp as f64 * 1e-9,
        observations: counts,
        filter,
        filter_online,
        odometry: odometry_report,
        landmarks_start_aligned: ate::landmark_error(
            &estimated,
            &truth_landmarks,
            &Pose2::IDENTITY,
        ),
        landmarks_best_fit: ate::landmark_error(&estimated, &truth_landmarks, &fit),
        landmarks_mapped: landmarks.len(),
        resamples: slam.stats().resamples,
        gated_fraction: slam.stats().gated_particle_observations as f64
            / (slam.stats().observations_used.max(1) as f64 * options.num_particles as f64),
        observation_batches: slam.stats().observation_batches,
        motion_only_samples: slam.stats().motion_only_samples,
        filter_wall_s,
        best_path,
        online_path,
        start_pose,
        landmarks,
    })
}

impl RobotRun {
    /// `trajectory.txt` (best particle), `trajectory_online.txt`, `odometry.txt` (all
    /// `stamp_s x y theta`, ground-truth frame) and `landmarks.txt` (`subject x y n_obs`).
    ///
    /// # Errors
    /// When a file cannot be written.
    pub fn write_files(&self, dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let write = |name: &str, points: &[StampedPose]| -> anyhow::Result<()> {
            let stamps: Vec<u64> = points.iter().map(|p| p.stamp_ns).collect();
            let poses: Vec<Pose2> = points.iter().map(|p| p.pose).collect();
            output::trajectory::write_trajectory(&dir.join(name), &stamps, &poses)?;
            Ok(())
        };
        write("trajectory.txt", &stamped_map(&self.best_path))?;
        write("trajectory_online.txt", &stamped_map(&self.online_path))?;
        write(
            "odometry.txt",
            &stamped_odometry(&self.best_path, self.start_pose),
        )?;
        let path = dir.join("landmarks.txt");
        let mut text =
            String::from("# subject x_m y_m observations (best particle, ground-truth frame)\n");
        for (id, p, n) in &self.landmarks {
            text.push_str(&format!("{id} {:.6} {:.6} {n}\n", p[0], p[1]));
        }
        let mut file = std::fs::File::create(&path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        file.write_all(text.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(())
    }
}
