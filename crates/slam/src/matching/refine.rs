//! Local refinement of a scan pose: robust point-to-endpoint-mean alignment. Each scan point
//! is paired with the nearest endpoint mean of an occupied cell of the sub-map (see
//! [`crate::grid::Tile`]) and Levenberg-Marquardt minimises
//! Σ (w_o²/N) ρ(|T·pᵢ - μᵢ|²/σ²) + w_t²|t - t₀|² + w_r²(θ - θ₀)² (ρ: Cauchy), re-pairing at
//! every step. The priors are Cartographer's Ceres scan matcher's; the data term replaces
//! its interpolated probability (whose ridge sits on cell centres, biasing axis-aligned
//! walls by up to half a cell) with the endpoint means, which keep sub-cell wall positions.
//! A 3 × 3 system needs no solver crate.

use crate::likelihood::{ProbabilityView, nearest_hit_line};
use crate::pose::{Pose2, normalize_angle};
use serde::{Deserialize, Serialize};

/// Cost weights and iteration limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefineOptions {
    /// Weight of the scan points as a whole (each point gets w_o/√N).
    pub occupied_space_weight: f64,
    /// Pull toward the prior translation (1/m): regularises directions the scan does not
    /// constrain (long corridors).
    pub translation_weight: f64,
    /// Pull toward the prior heading (1/rad).
    pub rotation_weight: f64,
    pub max_iterations: u32,
    /// Scale of the point residual (m): the Cauchy kernel's width, and the σ of the
    /// information matrix handed to the particle filter.
    pub point_sigma_m: f64,
    /// Pairs are searched within this many cells around a point's cell.
    pub correspondence_radius_cells: i32,
    /// Point-to-line pairing: where the endpoint means of the 3 × 3 cells around a point's
    /// partner lie on a line (smaller eigenvalue of their scatter at most this times the
    /// larger), the point is pulled along that line's normal only, so a wall constrains
    /// the pose across itself and not along (a corridor leaves its own direction to the
    /// prior and the motion model, and the information matrix says so). Elsewhere
    /// (corners, clutter) the pair stays point-to-point. 0 = point-to-point everywhere.
    pub line_max_planarity: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            occupied_space_weight: 1.0,
            translation_weight: 0.5,
            rotation_weight: 1.0,
            max_iterations: 15,
            point_sigma_m: 0.03,
            correspondence_radius_cells: 1,
            line_max_planarity: 0.0,
        }
    }
}

/// Refined pose with the information matrix of the scan term, (x, y, θ) in the grid frame,
/// and the share of points that found a pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    pub grid_from_robot: Pose2,
    /// Σ wᵢ JᵢᵀJᵢ / σ² over paired points (w: Cauchy weights).
    pub information: [[f64; 3]; 3],
    pub inlier_fraction: f64,
    /// Mean bicubically interpolated occupancy probability at the refined pose (0..1).
    pub mean_probability: f64,
}

struct Eval {
    cost: f64,
    h: [[f64; 3]; 3],
    g: [f64; 3],
    info: [[f64; 3]; 3],
    inliers: f64,
}

fn evaluate(
    view: &ProbabilityView<'_>,
    pose: &Pose2,
    prior: &Pose2,
    points: &[[f32; 2]],
    o: &RefineOptions,
) -> Eval {
    let grid = view.grid();
    let n = points.len().max(1) as f64;
    let wp = o.occupied_space_weight * o.occupied_space_weight / n;
    let inv_s2 = 1.0 / (o.point_sigma_m * o.point_sigma_m);
    let d_max = (f64::from(o.correspondence_radius_cells) + 0.5) * grid.resolution_m();
    let u_max = d_max * d_max * inv_s2;
    let (s, c) = pose.theta_rad.sin_cos();
    let mut h = [[0.0; 3]; 3];
    let mut info = [[0.0; 3]; 3];
    let mut g = [0.0; 3];
    let mut cost = 0.0;
    let mut inliers = 0.0;
    for p in points {
        let (px, py) = (f64::from(p[0]), f64::from(p[1]));
        let x = pose.x_m + c * px - s * py;
        let y = pose.y_m + s * px + c * py;
        let Some(pair) = nearest_hit_line(
            grid,
            x,
            y,
            o.correspondence_radius_cells,
            o.line_max_planarity,
        ) else {
            cost += wp * (1.0 + u_max).ln();
            continue;
        };
        let jt = [-s * px - c * py, c * px - s * py];
        // Residuals and their Jacobian rows in (x, y, θ): point-to-line, one residual along
        // the wall's normal n (row nᵀ[I | ∂p/∂θ]); point-to-point, (rx, ry) with rows
        // [1, 0, jt0] and [0, 1, jt1].
        let mut rows = [[0.0; 3]; 2];
        let mut r = [0.0; 2];
        let (m, u) = if let Some(((lx, ly), (nx, ny))) = pair.line {
            r[0] = nx * (x - lx) + ny * (y - ly);
            rows[0] = [nx, ny, nx * jt[0] + ny * jt[1]];
            (1, r[0] * r[0] * inv_s2)
        } else {
            r = [x - pair.mean_m.0, y - pair.mean_m.1];
            rows = [[1.0, 0.0, jt[0]], [0.0, 1.0, jt[1]]];
            (2, pair.d2 * inv_s2)
        };
        // Cauchy: ρ(u) = ln(1 + u), weight ρ'(u) = 1/(1 + u) (IRLS).
        cost += wp * (1.0 + u).ln();
        let w = 1.0 / (1.0 + u);
        inliers += 1.0;
        for (row, &rk) in rows.iter().zip(&r).take(m) {
            for a in 0..3 {
                g[a] += wp * w * inv_s2 * row[a] * rk;
                for b in 0..3 {
                    let v = w * inv_s2 * row[a] * row[b];
                    h[a][b] += wp * v;
                    info[a][b] += v;
                }
            }
        }
    }
    let (wt2, wr2) = (
        o.translation_weight * o.translation_weight,
        o.rotation_weight * o.rotation_weight,
    );
    let d = [
        pose.x_m - prior.x_m,
        pose.y_m - prior.y_m,
        normalize_angle(pose.theta_rad - prior.theta_rad),
    ];
    cost += wt2 * (d[0] * d[0] + d[1] * d[1]) + wr2 * d[2] * d[2];
    g[0] += wt2 * d[0];
    g[1] += wt2 * d[1];
    g[2] += wr2 * d[2];
    h[0][0] += wt2;
    h[1][1] += wt2;
    h[2][2] += wr2;
    Eval {
        cost,
        h,
        g,
        info,
        inliers: inliers / n,
    }
}

/// Solves the 3 × 3 system `a·x = b` (Cramer); None when singular.
#[must_use]
pub fn solve3(a: &[[f64; 3]; 3], b: &[f64; 3]) -> Option<[f64; 3]> {
    let det = det3(a);
    if !det.is_finite() || det.abs() < 1e-300 {
        return None;
    }
    let mut x = [0.0; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut m = *a;
        for r in 0..3 {
            m[r][k] = b[r];
        }
        *xk = det3(&m) / det;
    }
    Some(x)
}

#[must_use]
pub fn det3(a: &[[f64; 3]; 3]) -> f64 {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

/// Refines `start` (grid frame) with priors toward `prior`.
#[must_use]
pub fn refine(
    view: &ProbabilityView<'_>,
    start: &Pose2,
    prior: &Pose2,
    points_robot_m: &[[f32; 2]],
    options: &RefineOptions,
) -> Refined {
    let mut pose = *start;
    let mut cur = evaluate(view, &pose, prior, points_robot_m, options);
    let mut lambda = 1e-3;
    for _ in 0..options.max_iterations {
        let mut a = cur.h;
        for (i, row) in a.iter_mut().enumerate() {
            row[i] *= 1.0 + lambda;
        }
        let Some(step) = solve3(&a, &[-cur.g[0], -cur.g[1], -cur.g[2]]) else {
            break;
        };
        let cand = Pose2::new(
            pose.x_m + step[0],
            pose.y_m + step[1],
            pose.theta_rad + step[2],
        );
        let next = evaluate(view, &cand, prior, points_robot_m, options);
        if next.cost < cur.cost {
            pose = cand;
            cur = next;
            lambda = (lambda * 0.3).max(1e-7);
            if step[0].hypot(step[1]) < 1e-5 && step[2].abs() < 1e-5 {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e4 {
                break;
            }
        }
    }
    let (s, c) = pose.theta_rad.sin_cos();
    let n = points_robot_m.len().max(1) as f64;
    let mean_probability = points_robot_m
        .iter()
        .map(|p| {
            let (px, py) = (f64::from(p[0]), f64::from(p[1]));
            view.interpolate(pose.x_m + c * px - s * py, pose.y_m + s * px + c * py)
                .0
        })
        .sum::<f64>()
        / n;
    Refined {
        grid_from_robot: pose,
        information: cur.info,
        inlier_fraction: cur.inliers,
        mean_probability,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{InsertionModel, OccupancyGrid};
    use crate::scan::RangeScan;

    /// A corridor along x: two walls at y = -1.013 and y = 1.021, 30 m long, nothing else in
    /// range (beams that miss are dropped), seen from `pose` with 0.5° beams out to 8 m.
    fn corridor_scan(pose: &Pose2) -> RangeScan {
        let mut hits = Vec::new();
        for i in 0..720 {
            let rel = f64::from(i) * std::f64::consts::PI / 360.0;
            let a = pose.theta_rad + rel;
            let dy = a.sin();
            let t = [-1.013, 1.021]
                .iter()
                .map(|wall| (wall - pose.y_m) / dy)
                .filter(|t| t.is_finite() && *t > 0.0)
                .fold(f64::INFINITY, f64::min);
            if t < 8.0 {
                hits.push([(t * rel.cos()) as f32, (t * rel.sin()) as f32]);
            }
        }
        RangeScan {
            stamp_ns: 0,
            robot_from_laser: Pose2::IDENTITY,
            hits_robot_m: hits,
            misses_robot_m: vec![],
        }
    }

    fn corridor_grid() -> OccupancyGrid {
        let mut g = OccupancyGrid::new(0.05);
        let model = InsertionModel::default();
        for k in -6..=6 {
            let p = Pose2::new(0.5 * f64::from(k), 0.1, 0.02 * f64::from(k));
            g.insert_scan(&p, &corridor_scan(&p), &model);
        }
        g
    }

    #[test]
    fn point_to_line_recovers_the_offset_across_a_corridor_and_keeps_the_prior_along_it() {
        let g = corridor_grid();
        let view = ProbabilityView::new(&g, 0.1);
        let truth = Pose2::new(0.31, 0.12, 0.03);
        let scan = corridor_scan(&truth);
        // 4 cm off across the corridor, 6 cm off along it, 0.02 rad off in heading.
        let prior = Pose2::new(0.37, 0.16, 0.05);
        let line = RefineOptions {
            line_max_planarity: 0.1,
            ..RefineOptions::default()
        };
        let r = refine(&view, &prior, &prior, &scan.hits_robot_m, &line);
        let p = r.grid_from_robot;
        assert!((p.y_m - truth.y_m).abs() < 0.005, "across: {p:?}");
        assert!(
            (p.theta_rad - truth.theta_rad).abs() < 0.003,
            "heading: {p:?}"
        );
        // Along the corridor the scan says nothing: the pose stays at the prior's x.
        assert!((p.x_m - prior.x_m).abs() < 0.01, "along: {p:?}");
        // ... and the information says so (degenerate along x).
        assert!(
            r.information[0][0] < 0.05 * r.information[1][1],
            "information {:?}",
            r.information
        );
        // Point-to-point pairs give an isotropic translation information: a corridor is
        // invisible to it.
        let point = refine(
            &view,
            &prior,
            &prior,
            &scan.hits_robot_m,
            &RefineOptions::default(),
        );
        assert!(
            point.information[0][0] > 0.3 * point.information[1][1],
            "point-to-point information {:?}",
            point.information
        );
    }

    #[test]
    fn point_to_line_matches_point_to_point_where_corners_constrain_everything() {
        // The room of `matching::tests`: both pairings recover the pose.
        let mut g = OccupancyGrid::new(0.05);
        let model = InsertionModel::default();
        for p in [Pose2::new(0.0, 0.0, 0.0), Pose2::new(-1.0, 1.0, 0.5)] {
            for _ in 0..3 {
                g.insert_scan(&p, &crate::matching::tests::room_scan(&p), &model);
            }
        }
        let view = ProbabilityView::new(&g, 0.1);
        let truth = Pose2::new(0.53, -0.21, 0.12);
        let scan = crate::matching::tests::room_scan(&truth);
        let start = Pose2::new(0.55, -0.19, 0.11);
        let line = RefineOptions {
            line_max_planarity: 0.1,
            ..RefineOptions::default()
        };
        let r = refine(&view, &start, &start, &scan.hits_robot_m, &line);
        let e = truth.between(&r.grid_from_robot);
        assert!(
            e.translation_norm_m() < 0.005 && e.theta_rad.abs() < 0.003,
            "error {e:?}"
        );
        assert!(r.inlier_fraction > 0.9, "{}", r.inlier_fraction);
    }
}
