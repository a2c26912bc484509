//! The master's registry of objects of interest: observations from all robots, merged
//! into one track per object when they fall within a Mahalanobis gate of an existing track
//! of the same kind, and fused in information form. Deterministic: the same observations
//! in the same order give the same registry, and [`OoiRegistry::insert_all`] sorts a batch
//! first so its result does not depend on arrival order.

use super::ObjectKind;

/// One located detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OoiObservation {
    pub kind: ObjectKind,
    pub position_m: [f64; 2],
    pub covariance_m2: [[f64; 2]; 2],
    /// Which robot saw it.
    pub robot: u32,
    pub stamp_ns: u64,
}

/// One object as the registry knows it.
#[derive(Debug, Clone, PartialEq)]
pub struct OoiTrack {
    pub id: u32,
    pub kind: ObjectKind,
    pub position_m: [f64; 2],
    pub covariance_m2: [[f64; 2]; 2],
    pub observations: u32,
    /// Robots that saw it, ascending.
    pub robots: Vec<u32>,
    pub first_stamp_ns: u64,
    pub last_stamp_ns: u64,
}

/// What an insertion did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RegistryOutcome {
    New(u32),
    Merged(u32),
    /// A non-finite position or covariance: not stored.
    Rejected,
}

/// The de-duplicating registry.
#[derive(Debug, Clone, PartialEq)]
pub struct OoiRegistry {
    gate_chi2: f64,
    tracks: Vec<OoiTrack>,
    next_id: u32,
}

/// χ² with 2 degrees of freedom at 99 %.
pub const DEFAULT_GATE_CHI2: f64 = 9.21;

/// Added to covariances before inverting, so a zero covariance cannot make the gate
/// or the fusion singular (1 mm standard deviation).
const COVARIANCE_FLOOR_M2: f64 = 1e-6;

impl Default for OoiRegistry {
    fn default() -> Self {
        Self::new(DEFAULT_GATE_CHI2)
    }
}

fn add(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [
        [a[0][0] + b[0][0], a[0][1] + b[0][1]],
        [a[1][0] + b[1][0], a[1][1] + b[1][1]],
    ]
}

fn floored(a: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [
        [a[0][0] + COVARIANCE_FLOOR_M2, a[0][1]],
        [a[1][0], a[1][1] + COVARIANCE_FLOOR_M2],
    ]
}

fn inverse(a: &[[f64; 2]; 2]) -> Option<[[f64; 2]; 2]> {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    (det.abs() > 1e-300 && det.is_finite()).then(|| {
        [
            [a[1][1] / det, -a[0][1] / det],
            [-a[1][0] / det, a[0][0] / det],
        ]
    })
}

fn mul_vec(a: &[[f64; 2]; 2], v: [f64; 2]) -> [f64; 2] {
    [
        a[0][0] * v[0] + a[0][1] * v[1],
        a[1][0] * v[0] + a[1][1] * v[1],
    ]
}

impl OoiRegistry {
    /// A registry whose gate is `gate_chi2` on the squared Mahalanobis distance.
    #[must_use]
    pub fn new(gate_chi2: f64) -> Self {
        Self {
            gate_chi2,
            tracks: Vec::new(),
            next_id: 1,
        }
    }

    /// Tracks in id order.
    #[must_use]
    pub fn tracks(&self) -> &[OoiTrack] {
        &self.tracks
    }

    /// Squared Mahalanobis distance between an observation and a track.
    fn distance2(track: &OoiTrack, obs: &OoiObservation) -> Option<f64> {
        let s = floored(&add(&track.covariance_m2, &obs.covariance_m2));
        let inv = inverse(&s)?;
        let d = [
            obs.position_m[0] - track.position_m[0],
            obs.position_m[1] - track.position_m[1],
        ];
        let m = mul_vec(&inv, d);
        Some(d[0] * m[0] + d[1] * m[1])
    }

    /// Adds one observation: merged into the nearest gated track of its kind (lowest id on
    /// a tie), or a new track.
    pub fn insert(&mut self, obs: &OoiObservation) -> RegistryOutcome {
        let valid = obs
            .position_m
            .iter()
            .chain(obs.covariance_m2.iter().flatten())
            .all(|v| v.is_finite());
        if !valid {
            return RegistryOutcome::Rejected;
        }
        let best = self
            .tracks
            .iter()
            .enumerate()
            .filter(|(_, t)| t.kind == obs.kind)
            .filter_map(|(i, t)| Self::distance2(t, obs).map(|d| (i, d)))
            .filter(|&(_, d)| d < self.gate_chi2)
            .fold(None, |best: Option<(usize, f64)>, (i, d)| match best {
                Some((_, bd)) if bd <= d => best,
                _ => Some((i, d)),
            });
        if let Some((i, _)) = best {
            let t = &mut self.tracks[i];
            if let (Some(ia), Some(ib)) = (
                inverse(&floored(&t.covariance_m2)),
                inverse(&floored(&obs.covariance_m2)),
            ) && let Some(cov) = inverse(&add(&ia, &ib))
            {
                let wa = mul_vec(&ia, t.position_m);
                let wb = mul_vec(&ib, obs.position_m);
                t.position_m = mul_vec(&cov, [wa[0] + wb[0], wa[1] + wb[1]]);
                t.covariance_m2 = cov;
            }
            t.observations += 1;
            if let Err(at) = t.robots.binary_search(&obs.robot) {
                t.robots.insert(at, obs.robot);
            }
            t.first_stamp_ns = t.first_stamp_ns.min(obs.stamp_ns);
            t.last_stamp_ns = t.last_stamp_ns.max(obs.stamp_ns);
            return RegistryOutcome::Merged(t.id);
        }
        let id = self.next_id;
        self.next_id += 1;
        self.tracks.push(OoiTrack {
            id,
            kind: obs.kind,
            position_m: obs.position_m,
            covariance_m2: obs.covariance_m2,
            observations: 1,
            robots: vec![obs.robot],
            first_stamp_ns: obs.stamp_ns,
            last_stamp_ns: obs.stamp_ns,
        });
        RegistryOutcome::New(id)
    }

    /// Adds a batch in a canonical order (stamp, robot, kind, position), so the result does
    /// not depend on the order the batch arrived in.
    pub fn insert_all(&mut self, observations: &[OoiObservation]) -> Vec<RegistryOutcome> {
        let mut sorted: Vec<&OoiObservation> = observations.iter().collect();
        sorted.sort_by(|a, b| {
            (a.stamp_ns, a.robot, a.kind)
                .cmp(&(b.stamp_ns, b.robot, b.kind))
                .then(a.position_m[0].total_cmp(&b.position_m[0]))
                .then(a.position_m[1].total_cmp(&b.position_m[1]))
        });
        sorted.into_iter().map(|o| self.insert(o)).collect()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand::{SeedableRng, seq::SliceRandom};
    use rand_distr::{Distribution, Normal};

    fn obs(kind: ObjectKind, x: f64, y: f64, robot: u32, stamp_ns: u64) -> OoiObservation {
        OoiObservation {
            kind,
            position_m: [x, y],
            covariance_m2: [[0.04, 0.0], [0.0, 0.04]],
            robot,
            stamp_ns,
        }
    }

    #[test]
    fn repeated_detections_of_few_objects_collapse_to_one_track_each() {
        let truth = [
            (ObjectKind::Victim, 2.0, 3.0),
            (ObjectKind::Victim, 6.0, 3.0),
            (ObjectKind::Hazard, 2.2, 3.1),
        ];
        let noise = Normal::new(0.0, 0.1).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut all = Vec::new();
        for k in 0..60u64 {
            let (kind, x, y) = truth[(k % 3) as usize];
            let o = obs(
                kind,
                x + noise.sample(&mut rng),
                y + noise.sample(&mut rng),
                (k % 4) as u32,
                k,
            );
            all.push(o);
        }
        let mut reg = OoiRegistry::default();
        reg.insert_all(&all);
        assert_eq!(reg.tracks().len(), 3, "{:#?}", reg.tracks());
        for (t, (kind, x, y)) in reg.tracks().iter().zip(truth) {
            assert_eq!(t.kind, kind, "a hazard next to a victim stays separate");
            assert_eq!(t.observations, 20);
            assert!(
                (t.position_m[0] - x).hypot(t.position_m[1] - y) < 0.15,
                "{t:?}"
            );
            assert!(
                t.covariance_m2[0][0] < 0.04 / 10.0,
                "fusion shrinks the covariance"
            );
            assert_eq!(t.robots, vec![0, 1, 2, 3]);
        }
        // The same batch in another order gives the same registry.
        let mut shuffled = all.clone();
        shuffled.shuffle(&mut rng);
        let mut again = OoiRegistry::default();
        again.insert_all(&shuffled);
        assert_eq!(again, reg);
    }

    #[test]
    fn the_gate_separates_distinct_objects() {
        let mut reg = OoiRegistry::default();
        assert_eq!(
            reg.insert(&obs(ObjectKind::Victim, 0.0, 0.0, 1, 0)),
            RegistryOutcome::New(1)
        );
        // sqrt(9.21 * 0.08) = 0.86 m: 0.5 m merges, 1.2 m does not.
        assert_eq!(
            reg.insert(&obs(ObjectKind::Victim, 0.5, 0.0, 2, 1)),
            RegistryOutcome::Merged(1)
        );
        assert_eq!(
            reg.insert(&obs(ObjectKind::Victim, 0.0, 1.5, 2, 2)),
            RegistryOutcome::New(2)
        );
        let bad = obs(ObjectKind::Victim, f64::NAN, 0.0, 2, 3);
        assert_eq!(reg.insert(&bad), RegistryOutcome::Rejected);
        assert_eq!(reg.tracks().len(), 2);
    }
}
