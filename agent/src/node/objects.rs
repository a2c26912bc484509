//! Objects of interest (victims, hazards): camera blobs → direct least-squares ellipse fit
//! → position in the local map frame with its covariance (`meshslam_slam::ooi`) → this
//! robot's own de-duplicated list, published as `ooi/<robot>/<id>`; on the master, every
//! robot's objects de-duplicated into one registry.
//!
//! The robot's own list is an [`OoiRegistry`] in its local frame, so seeing the same
//! victim in 30 frames gives one object whose estimate tightens, re-published at most
//! every [`ObjectOptions::republish_period_ns`]. The master registry needs a common
//! frame: it takes objects published in the global frame, and this robot's own objects
//! through `global_from_local`; objects in another robot's local frame wait (counted in
//! [`ObjectCounters::awaiting_frame`]) until that robot publishes in the global frame.

use std::collections::BTreeMap;

use meshslam_slam::Pose2;
use meshslam_slam::ooi::{
    CameraIntrinsics, LocateNoise, ObjectKind, OoiObservation, OoiRegistry, OoiTrack,
    RegistryOutcome, fit_ellipse, locate,
};
use meshslam_wire::{CameraBlob, Frame, ObjectOfInterest, OoiKind, OoiStatus, RobotId};

/// The camera as the agent knows it (from its configuration or the simulator).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub intrinsics: CameraIntrinsics,
    pub robot_from_camera: Pose2,
    /// Pixel noise of the blob edge points (1 σ).
    pub pixel_noise_std_px: f64,
}

/// Parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectOptions {
    /// An updated object is published again at most this often.
    pub republish_period_ns: u64,
    /// Blobs with fewer edge points are ignored.
    pub min_edge_points: usize,
}

impl Default for ObjectOptions {
    fn default() -> Self {
        Self {
            republish_period_ns: 2_000_000_000,
            min_edge_points: 8,
        }
    }
}

/// Counters for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ObjectCounters {
    pub blobs: u64,
    pub located: u64,
    pub fit_failures: u64,
    pub published: u64,
    pub remote_in: u64,
    /// Remote objects in another robot's local frame (no common frame yet).
    pub awaiting_frame: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct Objects {
    robot: RobotId,
    options: ObjectOptions,
    camera: Option<CameraModel>,
    own: OoiRegistry,
    /// Per own track id: when it was last published, and whether it changed since.
    publish: BTreeMap<u32, (Option<u64>, bool)>,
    master: OoiRegistry,
    /// The latest version of every object heard from others, by (robot, id).
    remote: BTreeMap<(u16, u32), ObjectOfInterest>,
    counters: ObjectCounters,
    warned_no_camera: bool,
}

fn to_wire_kind(kind: ObjectKind) -> OoiKind {
    match kind {
        ObjectKind::Victim => OoiKind::Victim,
        ObjectKind::Hazard => OoiKind::Hazard,
    }
}

fn from_wire_kind(kind: OoiKind) -> ObjectKind {
    match kind {
        OoiKind::Victim => ObjectKind::Victim,
        _ => ObjectKind::Hazard,
    }
}

impl Objects {
    pub fn new(robot: RobotId, options: ObjectOptions) -> Self {
        Self {
            robot,
            options,
            camera: None,
            own: OoiRegistry::default(),
            publish: BTreeMap::new(),
            master: OoiRegistry::default(),
            remote: BTreeMap::new(),
            counters: ObjectCounters::default(),
            warned_no_camera: false,
        }
    }

    pub fn set_camera(&mut self, camera: CameraModel) {
        self.camera = Some(camera);
    }

    pub fn counters(&self) -> ObjectCounters {
        self.counters
    }

    /// This robot's own objects (local map frame).
    pub fn own(&self) -> &[OoiTrack] {
        self.own.tracks()
    }

    /// The master's registry (global frame); empty on a follower.
    pub fn registry(&self) -> &[OoiTrack] {
        self.master.tracks()
    }

    /// Locates the blobs of one image taken at `stamp_ns` from `local_from_robot` (pose
    /// covariance as the pose estimate's upper triangle xx, xy, xθ, yy, yθ, θθ).
    pub fn on_blobs(
        &mut self,
        stamp_ns: u64,
        blobs: &[CameraBlob],
        local_from_robot: &Pose2,
        pose_covariance: [f32; 6],
    ) {
        if blobs.is_empty() {
            return;
        }
        let Some(camera) = self.camera else {
            if !self.warned_no_camera {
                tracing::warn!("camera blobs arrived but no camera model is set: ignored");
                self.warned_no_camera = true;
            }
            return;
        };
        let c = pose_covariance.map(f64::from);
        let pose_cov = [[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]];
        for blob in blobs {
            self.counters.blobs += 1;
            if blob.edge_points_px.len() < self.options.min_edge_points {
                continue;
            }
            let points: Vec<[f64; 2]> = blob
                .edge_points_px
                .iter()
                .map(|p| [f64::from(p[0]), f64::from(p[1])])
                .collect();
            let mut noise = LocateNoise::from_pixel_noise(camera.pixel_noise_std_px, points.len());
            noise.pose_covariance = pose_cov;
            let located = fit_ellipse(&points)
                .map_err(|e| e.to_string())
                .and_then(|ellipse| {
                    locate(
                        &ellipse,
                        &camera.intrinsics,
                        &camera.robot_from_camera,
                        f64::from(blob.object_width_m),
                        local_from_robot,
                        &noise,
                    )
                    .map_err(|e| e.to_string())
                });
            let estimate = match located {
                Ok(e) => e,
                Err(err) => {
                    self.counters.fit_failures += 1;
                    tracing::trace!(%err, "blob not located");
                    continue;
                }
            };
            self.counters.located += 1;
            let obs = OoiObservation {
                kind: from_wire_kind(blob.kind),
                position_m: estimate.position_m,
                covariance_m2: estimate.covariance_m2,
                robot: u32::from(self.robot.0),
                stamp_ns,
            };
            match self.own.insert(&obs) {
                RegistryOutcome::New(id) | RegistryOutcome::Merged(id) => {
                    self.publish.entry(id).or_insert((None, true)).1 = true;
                }
                RegistryOutcome::Rejected => {}
            }
        }
    }

    /// Own objects due for publishing at `now_ns` (new ones at once, updated ones at the
    /// republish period), in id order, in the local frame. On the master, own objects
    /// also go into the registry through `global_from_local`.
    pub fn due(
        &mut self,
        now_ns: u64,
        is_master: bool,
        global_from_local: Option<Pose2>,
    ) -> Vec<ObjectOfInterest> {
        let mut out = Vec::new();
        for track in self.own.tracks() {
            let Some((last, dirty)) = self.publish.get_mut(&track.id) else {
                continue;
            };
            let due = *dirty
                && last
                    .is_none_or(|t| now_ns.saturating_sub(t) >= self.options.republish_period_ns);
            if !due {
                continue;
            }
            *last = Some(now_ns);
            *dirty = false;
            self.counters.published += 1;
            out.push(wire_object(self.robot, track, Frame::Local));
        }
        if is_master && let Some(g) = global_from_local {
            for o in &out {
                let (x, y) = g.transform_point(f64::from(o.x_m), f64::from(o.y_m));
                let cov = rotate_cov(&g, o.covariance);
                self.master.insert(&OoiObservation {
                    kind: from_wire_kind(o.kind),
                    position_m: [x, y],
                    covariance_m2: cov,
                    robot: u32::from(self.robot.0),
                    stamp_ns: now_ns,
                });
            }
        }
        out
    }

    /// An object another robot published.
    pub fn on_remote(&mut self, now_ns: u64, ooi: &ObjectOfInterest, is_master: bool) {
        self.counters.remote_in += 1;
        self.remote.insert((ooi.robot.0, ooi.id), ooi.clone());
        if !is_master {
            return;
        }
        if ooi.frame != Frame::Global {
            self.counters.awaiting_frame += 1;
            return;
        }
        let c = ooi.covariance.map(f64::from);
        self.master.insert(&OoiObservation {
            kind: from_wire_kind(ooi.kind),
            position_m: [f64::from(ooi.x_m), f64::from(ooi.y_m)],
            covariance_m2: [[c[0], c[1]], [c[1], c[2]]],
            robot: u32::from(ooi.robot.0),
            stamp_ns: now_ns,
        });
    }

    /// The latest version of every object heard from other robots.
    pub fn remote(&self) -> &BTreeMap<(u16, u32), ObjectOfInterest> {
        &self.remote
    }
}

/// `R Σ Rᵀ` for a covariance given as the upper triangle `[xx, xy, yy]`.
fn rotate_cov(g: &Pose2, c: [f32; 3]) -> [[f64; 2]; 2] {
    let (s, co) = g.theta_rad.sin_cos();
    let m = [
        [f64::from(c[0]), f64::from(c[1])],
        [f64::from(c[1]), f64::from(c[2])],
    ];
    let r = [[co, -s], [s, co]];
    let mut rm = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            rm[i][j] = r[i][0] * m[0][j] + r[i][1] * m[1][j];
        }
    }
    let mut out = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            out[i][j] = rm[i][0] * r[j][0] + rm[i][1] * r[j][1];
        }
    }
    out
}

#[allow(clippy::cast_possible_truncation)]
fn wire_object(robot: RobotId, track: &OoiTrack, frame: Frame) -> ObjectOfInterest {
    let c = track.covariance_m2;
    // More sightings, more confidence: 1 - 1/(1 + n/3), in (0, 1).
    let confidence = 1.0 - 1.0 / (1.0 + f64::from(track.observations) / 3.0);
    ObjectOfInterest {
        id: track.id,
        robot,
        x_m: track.position_m[0] as f32,
        y_m: track.position_m[1] as f32,
        covariance: [c[0][0] as f32, c[0][1] as f32, c[1][1] as f32],
        frame,
        kind: to_wire_kind(track.kind),
        status: OoiStatus::Unconfirmed,
        confidence: confidence as f32,
        first_seen_ns: track.first_stamp_ns,
        note: String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Edge points of a circle of radius `r_px` at column `u`, row `v`.
    fn blob(u: f64, v: f64, r_px: f64, width_m: f32) -> CameraBlob {
        let edge_points_px = (0..32)
            .map(|k| {
                let t = f64::from(k) / 32.0 * std::f64::consts::TAU;
                #[allow(clippy::cast_possible_truncation)]
                [(u + r_px * t.cos()) as f32, (v + r_px * t.sin()) as f32]
            })
            .collect();
        CameraBlob {
            kind: OoiKind::Victim,
            edge_points_px,
            object_width_m: width_m,
        }
    }

    fn camera() -> CameraModel {
        CameraModel {
            intrinsics: CameraIntrinsics::from_fov(640, 480, 60f64.to_radians()),
            robot_from_camera: Pose2::IDENTITY,
            pixel_noise_std_px: 0.5,
        }
    }

    #[test]
    fn a_centred_blob_is_located_ahead_and_repeated_sightings_merge() {
        let mut objects = Objects::new(RobotId(2), ObjectOptions::default());
        objects.set_camera(camera());
        let k = camera().intrinsics;
        // A 0.5 m wide object 4 m ahead: apparent width f · 0.5 / 4.
        let r_px = k.focal_px * 0.5 / 4.0 / 2.0;
        let cov = [1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-4];
        for i in 0..5 {
            objects.on_blobs(i, &[blob(k.cx_px, 240.0, r_px, 0.5)], &Pose2::IDENTITY, cov);
        }
        assert_eq!(objects.own().len(), 1);
        let p = objects.own()[0].position_m;
        assert!((p[0] - 4.0).abs() < 0.05 && p[1].abs() < 0.05, "{p:?}");
        let out = objects.due(10, false, None);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].robot, RobotId(2));
        assert_eq!(out[0].frame, Frame::Local);
        // Nothing changed since: nothing due.
        assert!(objects.due(3_000_000_000, false, None).is_empty());
    }

    #[test]
    fn the_master_registers_own_objects_through_the_global_frame() {
        let mut objects = Objects::new(RobotId(1), ObjectOptions::default());
        objects.set_camera(camera());
        let k = camera().intrinsics;
        let r_px = k.focal_px * 0.5 / 2.0 / 2.0;
        objects.on_blobs(
            0,
            &[blob(k.cx_px, 240.0, r_px, 0.5)],
            &Pose2::IDENTITY,
            [0.0; 6],
        );
        let g = Pose2::new(10.0, 0.0, std::f64::consts::FRAC_PI_2);
        let out = objects.due(1, true, Some(g));
        assert_eq!(out.len(), 1);
        let reg = objects.registry();
        assert_eq!(reg.len(), 1);
        // 2 m ahead in the local frame is (10, 2) in the global one.
        assert!((reg[0].position_m[0] - 10.0).abs() < 0.05, "{reg:?}");
        assert!((reg[0].position_m[1] - 2.0).abs() < 0.05, "{reg:?}");
    }
}
