//! A robot's landmark map, shared so other robots can fuse it (issue 4: cooperative
//! landmark SLAM, e.g. MR.CLAM).
//!
//! Published periodically on `robot/<id>/landmarks` as a full snapshot (a lost message is
//! repaired by the next one; a receiver keeps only the newest snapshot per sender, so a
//! repeated message adds nothing). Every estimate is built from the sender's **own**
//! observations only: it never contains what the sender received, which is what lets a
//! receiver fuse the snapshots of different senders without counting one observation twice.

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::msg::pose::Frame;
use crate::validate::{covariance, finite, max_len};

/// Most landmarks one snapshot carries (about 22 bytes each: 22 KiB, well under the cap).
pub const MAX_SHARED_LANDMARKS: usize = 1024;

/// One landmark: identity (known data association, e.g. an MR.CLAM subject number), mean
/// and covariance in the sender's map frame, and how many observations it rests on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SharedLandmark {
    pub id: u32,
    pub x_m: f32,
    pub y_m: f32,
    /// Upper triangle of the 2x2 covariance of (x, y), row-major `[xx, xy, yy]` (m²);
    /// positive definite.
    pub covariance_m2: [f32; 3],
    /// Observations fused into the estimate (>= 1).
    pub observations: u32,
}

/// The sender's landmark map (its most probable particle's), own observations only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarkMap {
    /// The frame of every mean: the sender's local map frame, or the global frame.
    pub frame: Frame,
    /// Sorted by `id`, each id once.
    pub landmarks: Vec<SharedLandmark>,
}

impl Message for LandmarkMap {
    const KIND: MessageKind = MessageKind::LandmarkMap;

    fn validate(&self) -> Result<(), WireError> {
        max_len("landmarks", self.landmarks.len(), MAX_SHARED_LANDMARKS)?;
        let mut previous: Option<u32> = None;
        for l in &self.landmarks {
            if previous.is_some_and(|p| p >= l.id) {
                return Err(WireError::invalid(
                    "landmarks",
                    format!("id {} out of order or repeated", l.id),
                ));
            }
            previous = Some(l.id);
            finite("x_m", l.x_m)?;
            finite("y_m", l.y_m)?;
            covariance("covariance_m2", &l.covariance_m2)?;
            let [xx, xy, yy] = l.covariance_m2.map(f64::from);
            if !(xx > 0.0 && yy > 0.0 && xx * yy - xy * xy > 0.0) {
                return Err(WireError::invalid(
                    "covariance_m2",
                    format!("landmark {} covariance is not positive definite", l.id),
                ));
            }
            if l.observations == 0 {
                return Err(WireError::invalid(
                    "observations",
                    format!("landmark {} rests on no observation", l.id),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envelope::{Envelope, decode, encode};
    use crate::ids::{NodeId, RobotId};
    use crate::samples;

    fn env(map: LandmarkMap) -> Envelope<LandmarkMap> {
        Envelope::new(NodeId::Robot(RobotId(2)), 7, 1_248_272_000_000_000_000, map)
    }

    #[test]
    fn round_trip_and_size() {
        let e = env(samples::landmark_map());
        let bytes = encode(&e).unwrap();
        assert_eq!(decode::<LandmarkMap>(&bytes).unwrap(), e);
        // Header ~15 bytes + about 24 per landmark.
        assert!(
            bytes.len() <= 15 + 25 * e.payload.landmarks.len(),
            "{}",
            bytes.len()
        );
    }

    #[test]
    fn trailing_bytes_and_garbage_are_errors() {
        let mut bytes = encode(&env(samples::landmark_map())).unwrap();
        bytes.extend_from_slice(&[0xde, 0xad]);
        assert_eq!(
            decode::<LandmarkMap>(&bytes),
            Err(WireError::TrailingBytes(2))
        );
        let version = u8::try_from(crate::PROTOCOL_VERSION).unwrap();
        let garbage = [
            version,
            MessageKind::LandmarkMap as u8,
            0xff,
            0xff,
            0xff,
            0xff,
        ];
        assert!(matches!(
            decode::<LandmarkMap>(&garbage),
            Err(WireError::Malformed(_))
        ));
        // A truncated snapshot is never half-accepted.
        let whole = encode(&env(samples::landmark_map())).unwrap();
        for cut in 0..whole.len() {
            assert!(decode::<LandmarkMap>(&whole[..cut]).is_err(), "cut {cut}");
        }
    }

    #[test]
    fn invalid_maps_are_refused_both_ways() {
        let base = samples::landmark_map();
        type Mutation = Box<dyn Fn(&mut LandmarkMap)>;
        let mutations: Vec<(&str, Mutation)> = vec![
            (
                "landmarks",
                Box::new(|m| m.landmarks[1].id = m.landmarks[0].id),
            ),
            ("landmarks", Box::new(|m| m.landmarks.swap(0, 1))),
            ("x_m", Box::new(|m| m.landmarks[0].x_m = f32::NAN)),
            ("y_m", Box::new(|m| m.landmarks[0].y_m = f32::INFINITY)),
            (
                "covariance_m2",
                Box::new(|m| m.landmarks[0].covariance_m2 = [0.0, 0.0, 1.0]),
            ),
            (
                "covariance_m2",
                Box::new(|m| m.landmarks[0].covariance_m2 = [1.0, 1.0, 1.0]),
            ),
            (
                "covariance_m2",
                Box::new(|m| m.landmarks[0].covariance_m2 = [-1.0, 0.0, 1.0]),
            ),
            (
                "observations",
                Box::new(|m| m.landmarks[0].observations = 0),
            ),
            (
                "landmarks",
                Box::new(|m| {
                    let l = m.landmarks[0];
                    m.landmarks = (0..=MAX_SHARED_LANDMARKS as u32)
                        .map(|id| SharedLandmark { id, ..l })
                        .collect();
                }),
            ),
        ];
        for (field, mutate) in &mutations {
            let mut map = base.clone();
            mutate(&mut map);
            let e = env(map);
            match encode(&e) {
                Err(WireError::InvalidField { field: f, .. }) => assert_eq!(f, *field),
                other => panic!("{field}: encode gave {other:?}"),
            }
            // Bypass encode's check to put the bad value on the wire.
            let bytes = postcard::to_stdvec(&e).unwrap();
            match decode::<LandmarkMap>(&bytes) {
                Err(WireError::InvalidField { field: f, .. }) => assert_eq!(f, *field),
                other => panic!("{field}: decode gave {other:?}"),
            }
        }
    }
}
