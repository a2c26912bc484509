//! Lone matches checked through a third robot. PCM works per robot pair and trusts a pair
//! only when at least `min_clique_size` of its matches agree, so a robot that met each of
//! two others once stays apart even when both meetings are right. Here two such lone
//! matches, `m1` between robots r and s and `m2` between r and t, are checked against the
//! alignment of s and t that PCM already accepted: the route r → s (m1) → t (the joined
//! pair) must put `m2`'s sub-map of t where `m2` puts it. The cycle's noise is PCM's model
//! (three matches, each chain's drift per sub-map step, rotation times the lever arm).
//! A match in at least one consistent cycle is accepted with its partner.

use super::options::{ConsistencyOptions, InterMatchOptions};
use super::pcm::{PcmCandidate, cycle_chi2};
use super::types::{InterConstraintId, RobotId};
use crate::pose::Pose2;
use std::collections::{BTreeMap, BTreeSet};

/// A match's implied transform between its robots' frames, `u_from_v` for `u < v`.
fn frame_from(c: &PcmCandidate) -> Pose2 {
    c.robot_from_a * c.a_from_b * c.robot_from_b.inverse()
}

/// The frames' transform `x_from_y` implied by `c`, whichever order its robots are in, with
/// the match's sub-map in `x` and in `y`: `(x_from_y, in_x, in_y)`.
fn oriented(c: &PcmCandidate, x: RobotId) -> (Pose2, (u32, Pose2), (u32, Pose2)) {
    let a = (c.id.a.index.0, c.robot_from_a);
    let b = (c.id.b.index.0, c.robot_from_b);
    if c.id.a.robot == x {
        (frame_from(c), a, b)
    } else {
        (frame_from(c).inverse(), b, a)
    }
}

/// Ids of the lone candidates that close a consistent cycle through a joined pair.
/// `joined`: per joined robot pair `(u, v)`, `u < v`, its best accepted match; `lone`: per
/// robot pair without an accepted set, its candidates. Both sorted (BTreeMap): the answer
/// is a function of the inputs.
#[must_use]
pub fn accepted_through_third_robot(
    joined: &BTreeMap<(RobotId, RobotId), PcmCandidate>,
    lone: &BTreeMap<(RobotId, RobotId), Vec<PcmCandidate>>,
    matching: &InterMatchOptions,
    options: &ConsistencyOptions,
) -> BTreeSet<InterConstraintId> {
    let mut out = BTreeSet::new();
    let robots: BTreeSet<RobotId> = lone.keys().flat_map(|(u, v)| [*u, *v]).collect();
    let pair = |x: RobotId, y: RobotId| if x < y { (x, y) } else { (y, x) };
    for &r in &robots {
        for (&(s0, t0), best) in joined {
            if s0 == r || t0 == r {
                continue;
            }
            for (s, t) in [(s0, t0), (t0, s0)] {
                let (Some(with_s), Some(with_t)) = (lone.get(&pair(r, s)), lone.get(&pair(r, t)))
                else {
                    continue;
                };
                // s_from_t through the joined pair, and its sub-maps in s and t.
                let (s_from_t, j_in_s, j_in_t) = oriented(best, s);
                for m1 in with_s {
                    let (r_from_s, a1, b1) = oriented(m1, r);
                    for m2 in with_t {
                        let (r_from_t, a2, c2) = oriented(m2, r);
                        let route = r_from_s * s_from_t;
                        let e = r_from_t.inverse() * route;
                        // Where the two routes put m2's sub-map of t.
                        let p = c2.1;
                        let moved = e * p;
                        let dx = moved.x_m - p.x_m;
                        let dy = moved.y_m - p.y_m;
                        let gap = f64::from(a1.0.abs_diff(a2.0))
                            + f64::from(b1.0.abs_diff(j_in_s.0))
                            + f64::from(c2.0.abs_diff(j_in_t.0));
                        let lever_m =
                            a1.1.between(&a2.1)
                                .translation_norm_m()
                                .max(b1.1.between(&j_in_s.1).translation_norm_m())
                                .max(c2.1.between(&j_in_t.1).translation_norm_m());
                        let chi2 =
                            cycle_chi2((dx, dy, e.theta_rad), 3.0, gap, lever_m, matching, options);
                        if chi2 <= options.chi2_threshold {
                            out.insert(m1.id);
                            out.insert(m2.id);
                        }
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::merge::types::SubmapKey;

    /// Robots 0, 1, 2 with frames `world_from_robot`; a sub-map of robot `u` at `pu` and of
    /// `v` at `pv` (world); the match between them, optionally perturbed.
    fn candidate(
        frames: &[Pose2],
        (u, iu, pu): (u32, u32, Pose2),
        (v, iv, pv): (u32, u32, Pose2),
        error: Pose2,
    ) -> PcmCandidate {
        let robot_from_a = frames[u as usize].inverse() * pu;
        let robot_from_b = frames[v as usize].inverse() * pv;
        PcmCandidate {
            id: InterConstraintId {
                a: SubmapKey::new(u, iu),
                b: SubmapKey::new(v, iv),
            },
            a_from_b: pu.between(&pv) * error,
            score: 0.7,
            robot_from_a,
            robot_from_b,
        }
    }

    #[test]
    fn two_right_lone_matches_agree_through_the_joined_pair_and_a_wrong_one_does_not() {
        let frames = [
            Pose2::IDENTITY,
            Pose2::new(5.0, -3.0, 1.2),
            Pose2::new(-4.0, 8.0, -2.0),
        ];
        let at = |x, y| Pose2::new(x, y, 0.3);
        // 0 and 2 joined; robot 1 met each of them once.
        let joined_02 = candidate(
            &frames,
            (0, 0, at(0.0, 0.0)),
            (2, 3, at(1.0, 0.5)),
            Pose2::IDENTITY,
        );
        let m01 = candidate(
            &frames,
            (0, 4, at(6.0, 2.0)),
            (1, 1, at(6.5, 2.0)),
            Pose2::IDENTITY,
        );
        let m12 = candidate(
            &frames,
            (1, 5, at(3.0, 7.0)),
            (2, 6, at(3.2, 7.1)),
            Pose2::IDENTITY,
        );
        let mut joined = BTreeMap::new();
        joined.insert((RobotId(0), RobotId(2)), joined_02);
        let mut lone = BTreeMap::new();
        lone.insert((RobotId(0), RobotId(1)), vec![m01]);
        lone.insert((RobotId(1), RobotId(2)), vec![m12]);
        let m = InterMatchOptions::default();
        let o = ConsistencyOptions::default();
        let ok = accepted_through_third_robot(&joined, &lone, &m, &o);
        assert_eq!(ok, [m01.id, m12.id].into_iter().collect());

        // The same with robot 1's match to robot 2 off by 2 m and 0.3 rad: nothing accepted.
        let wrong = candidate(
            &frames,
            (1, 5, at(3.0, 7.0)),
            (2, 6, at(3.2, 7.1)),
            Pose2::new(2.0, 0.0, 0.3),
        );
        lone.insert((RobotId(1), RobotId(2)), vec![wrong]);
        assert!(accepted_through_third_robot(&joined, &lone, &m, &o).is_empty());
    }
}
