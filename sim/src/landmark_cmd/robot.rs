//! One robot alone through the landmark filter, and its evaluation.

use std::io::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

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
    /// Detections of other robots: counted, not used (in either mode).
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
    /// Landmarks in the robot's map (own, or own and received).
    pub landmarks_mapped: usize,
    /// Landmarks the robot observed itself.
    pub landmarks_own: usize,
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

/// One robot's log fed to its filter event by event (odometry records and camera frames
/// in time order), so several robots can be interleaved in global time order.
pub(crate) struct Replay<'a> {
    dataset: &'a MrclamDataset,
    robot: &'a MrclamRobot,
    truth: Vec<StampedPose>,
    first_stamp_ns: u64,
    last_stamp_ns: u64,
    start_pose: Pose2,
    pub(crate) slam: FastSlam,
    counts: ObservationCounts,
    batch: Vec<RangeBearing>,
    /// Next odometry record and next measurement.
    i: usize,
    j: usize,
    /// Time spent inside the filter (and the loop around it).
    wall: Duration,
}

impl<'a> Replay<'a> {
    /// A filter started at the ground-truth pose of the robot's first odometry stamp.
    ///
    /// # Errors
    /// No odometry, no ground truth at the start, invalid options.
    pub(crate) fn new(
        dataset: &'a MrclamDataset,
        robot: &'a MrclamRobot,
        options: &LandmarkSlamOptions,
        seed: u64,
    ) -> anyhow::Result<Self> {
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
        let last_stamp_ns = robot.odometry.last().map_or(first.stamp_ns, |r| r.stamp_ns);
        let start_pose = ate::interpolate(&truth, first.stamp_ns, MAX_TRUTH_GAP_NS)
            .context("no ground truth at the first odometry stamp (needed for the start pose)")?;
        let slam = FastSlam::new(options.clone(), seed, first.stamp_ns, start_pose)?;
        Ok(Self {
            dataset,
            robot,
            truth,
            first_stamp_ns: first.stamp_ns,
            last_stamp_ns,
            start_pose,
            slam,
            counts: ObservationCounts::default(),
            batch: Vec::new(),
            i: 0,
            j: 0,
            wall: Duration::ZERO,
        })
    }

    pub(crate) fn robot(&self) -> u32 {
        self.robot.robot
    }

    pub(crate) fn first_stamp_ns(&self) -> u64 {
        self.first_stamp_ns
    }

    fn take_odometry(&self) -> Option<bool> {
        match (
            self.robot.odometry.get(self.i),
            self.robot.measurements.get(self.j),
        ) {
            (Some(o), Some(m)) => Some(o.stamp_ns <= m.stamp_ns),
            (Some(_), None) => Some(true),
            (None, Some(_)) => Some(false),
            (None, None) => None,
        }
    }

    /// Stamp of the next event, `None` at the end of the log.
    pub(crate) fn next_stamp_ns(&self) -> Option<u64> {
        match self.take_odometry()? {
            true => self.robot.odometry.get(self.i).map(|o| o.stamp_ns),
            false => self.robot.measurements.get(self.j).map(|m| m.stamp_ns),
        }
    }

    /// Feeds the next event: one odometry record, or all detections of one camera frame
    /// (same stamp) as one batch.
    ///
    /// # Errors
    /// A filter error (time going backwards, non-finite velocity).
    pub(crate) fn step(&mut self) -> anyhow::Result<()> {
        let started = Instant::now();
        let result = self.step_inner();
        self.wall += started.elapsed();
        result
    }

    fn step_inner(&mut self) -> anyhow::Result<()> {
        let Some(take_odometry) = self.take_odometry() else {
            return Ok(());
        };
        if take_odometry {
            let o = &self.robot.odometry[self.i];
            self.slam.add_velocity(&VelocityInput {
                stamp_ns: o.stamp_ns,
                v_mps: o.v_mps,
                omega_radps: o.omega_radps,
            })?;
            self.i += 1;
            return Ok(());
        }
        let measurements = &self.robot.measurements;
        let stamp_ns = measurements[self.j].stamp_ns;
        self.batch.clear();
        while let Some(m) = measurements.get(self.j).filter(|m| m.stamp_ns == stamp_ns) {
            self.j += 1;
            if stamp_ns < self.first_stamp_ns {
                self.counts.before_start += 1;
                continue;
            }
            match self.dataset.subject(m.barcode) {
                Some(Subject::Landmark(subject)) => {
                    self.counts.landmark += 1;
                    self.batch.push(RangeBearing {
                        landmark_id: subject,
                        range_m: m.range_m,
                        bearing_rad: m.bearing_rad,
                    });
                }
                Some(Subject::Robot(_)) => self.counts.robot += 1,
                None => self.counts.unknown_barcode += 1,
            }
        }
        if !self.batch.is_empty() {
            self.slam.add_observations(stamp_ns, &self.batch)?;
        }
        Ok(())
    }

    /// Scores the filter against ground truth. The landmark map is
    /// [`FastSlam::fused_landmarks`]: the robot's own map alone, or fused with what it
    /// received from the others.
    pub(crate) fn finish(self) -> RobotRun {
        let Replay {
            dataset,
            robot,
            truth,
            first_stamp_ns,
            last_stamp_ns,
            start_pose,
            slam,
            mut counts,
            wall,
            ..
        } = self;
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
            .fused_landmarks()
            .iter()
            .map(|l| {
                (
                    l.landmark_id,
                    [l.estimate.mean_m.x, l.estimate.mean_m.y],
                    l.estimate.num_observations,
                )
            })
            .collect();
        let estimated: Vec<(u32, [f64; 2])> =
            landmarks.iter().map(|(id, p, _)| (*id, *p)).collect();
        let truth_landmarks: Vec<(u32, [f64; 2])> = dataset
            .landmarks
            .iter()
            .map(|l| (l.subject, [l.x_m, l.y_m]))
            .collect();
        let fit = filter.map_or(Pose2::IDENTITY, |f| {
            let [x, y, t] = f.best_fit_transform;
            Pose2::new(x, y, t)
        });
        let num_particles = slam.options().num_particles;
        let stats = slam.stats();
        RobotRun {
            robot: robot.robot,
            start_stamp_s: first_stamp_ns as f64 * 1e-9,
            end_stamp_s: last_stamp_ns as f64 * 1e-9,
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
            landmarks_own: slam.landmarks().len(),
            resamples: stats.resamples,
            gated_fraction: stats.gated_particle_observations as f64
                / (stats.observations_used.max(1) as f64 * num_particles as f64),
            observation_batches: stats.observation_batches,
            motion_only_samples: stats.motion_only_samples,
            filter_wall_s: wall.as_secs_f64(),
            best_path,
            online_path,
            start_pose,
            landmarks,
        }
    }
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
    let mut replay = Replay::new(dataset, robot, options, seed)?;
    while replay.next_stamp_ns().is_some() {
        replay.step()?;
    }
    Ok(replay.finish())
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
