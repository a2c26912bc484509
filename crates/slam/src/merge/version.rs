//! The global map version: a SHA-256 digest over the canonical, sorted encoding of the set
//! of sub-maps (keys and content hashes), the intra-robot constraints, the accepted
//! inter-robot constraints and the operator's rejections. Arrival order cannot change it.
//! Poses enter quantised to micrometres and microradians (little-endian i64), so the
//! digest does not hinge on the last bits of a float.

use super::types::{InterConstraintId, IntraConstraint, SubmapKey};
use crate::pose::Pose2;
use crate::submap::Submap;
use sha2::{Digest, Sha256};

/// Domain tag of the digest encoding; bump when the encoding changes.
const DIGEST_TAG: &[u8] = b"meshslam/map-version/1";
const CONTENT_TAG: &[u8] = b"meshslam/submap-content/1";

/// A version of the global map. `digest` identifies the content (equal on every node that
/// holds the same set); `number` counts the distinct digests this merger has produced
/// (local, monotone).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct MapVersion {
    pub number: u64,
    pub digest: [u8; 32],
}

impl MapVersion {
    /// The digest as lowercase hex.
    #[must_use]
    pub fn digest_hex(&self) -> String {
        self.digest.iter().map(|b| format!("{b:02x}")).collect()
    }
}

fn quantise(value: f64, scale: f64) -> [u8; 8] {
    let q = (value * scale).round();
    let q = if q.is_finite() { q as i64 } else { i64::MIN };
    q.to_le_bytes()
}

fn put_pose(hasher: &mut Sha256, pose: &Pose2) {
    hasher.update(quantise(pose.x_m, 1e6));
    hasher.update(quantise(pose.y_m, 1e6));
    hasher.update(quantise(pose.theta_rad, 1e6));
}

fn put_key(hasher: &mut Sha256, key: &SubmapKey) {
    hasher.update(key.robot.0.to_le_bytes());
    hasher.update(key.index.0.to_le_bytes());
}

/// The map digest over already sorted inputs (the caller holds them in `BTreeMap`s).
pub(crate) fn map_digest<'a>(
    submaps: impl ExactSizeIterator<Item = (&'a SubmapKey, &'a [u8; 32])>,
    intra: impl ExactSizeIterator<Item = &'a IntraConstraint>,
    accepted: impl ExactSizeIterator<Item = (&'a InterConstraintId, &'a Pose2)>,
    operator_rejected: impl ExactSizeIterator<Item = &'a InterConstraintId>,
) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(DIGEST_TAG);
    h.update((submaps.len() as u64).to_le_bytes());
    for (key, hash) in submaps {
        put_key(&mut h, key);
        h.update(hash);
    }
    h.update((intra.len() as u64).to_le_bytes());
    for c in intra {
        put_key(&mut h, &c.from_key());
        put_key(&mut h, &c.to_key());
        put_pose(&mut h, &c.from_from_to);
        for v in c.information.iter().flatten() {
            h.update(quantise(*v, 1e3));
        }
    }
    h.update((accepted.len() as u64).to_le_bytes());
    for (id, a_from_b) in accepted {
        put_key(&mut h, &id.a);
        put_key(&mut h, &id.b);
        put_pose(&mut h, a_from_b);
    }
    h.update((operator_rejected.len() as u64).to_le_bytes());
    for id in operator_rejected {
        put_key(&mut h, &id.a);
        put_key(&mut h, &id.b);
    }
    h.finalize().into()
}

/// SHA-256 of a sub-map's canonical content: its index, anchor pose, resolution and every
/// known cell's index and log-odds (in the grid's deterministic cell order). Producers
/// that hash the encoded wire bytes instead may use that; the merge only needs the same
/// hash for the same sub-map on every node.
#[must_use]
pub fn submap_content_hash(robot_from_submap: &Pose2, submap: &Submap) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(CONTENT_TAG);
    h.update(submap.id.0.to_le_bytes());
    put_pose(&mut h, robot_from_submap);
    h.update(submap.grid.resolution_m().to_le_bytes());
    submap.grid.for_each_known(|cell, l| {
        h.update(cell.x.to_le_bytes());
        h.update(cell.y.to_le_bytes());
        h.update(l.to_le_bytes());
    });
    h.finalize().into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::submap::SubmapIndex;

    #[test]
    fn content_hash_sees_a_cell_and_the_pose() {
        let mut s = Submap::new(SubmapIndex(1), Pose2::IDENTITY, 0.05, 256);
        let h0 = submap_content_hash(&Pose2::IDENTITY, &s);
        let c = s.grid.cell_of(0.3, 0.2);
        s.grid.update_log_odds(c, 0.5, -2.0, 2.0);
        let h1 = submap_content_hash(&Pose2::IDENTITY, &s);
        assert_ne!(h0, h1);
        assert_ne!(h1, submap_content_hash(&Pose2::new(0.0, 0.0, 0.1), &s));
        assert_eq!(h1, submap_content_hash(&Pose2::IDENTITY, &s.clone()));
    }

    #[test]
    fn hex_is_64_chars() {
        let v = MapVersion {
            number: 1,
            digest: [0xab; 32],
        };
        assert_eq!(v.digest_hex().len(), 64);
        assert!(v.digest_hex().starts_with("abab"));
    }
}
