//! Local refinement of a scan pose on the bicubically interpolated probability grid:
//! Levenberg-Marquardt on Σ (w_o/√N)²(1 - P(T·pᵢ))² + w_t²|t - t₀|² + w_r²(θ - θ₀)², the cost
//! of Cartographer's Ceres scan matcher, solved here by a 3 × 3 Gauss-Newton step (no
//! solver crate needed for three unknowns).

use crate::likelihood::ProbabilityView;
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
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self { occupied_space_weight: 1.0, translation_weight: 1.0, rotation_weight: 2.0, max_iterations: 12 }
    }
}

/// Refined pose with the Gauss-Newton information matrix of the scan term (in (x, y, θ),
/// grid frame) and the mean interpolated probability.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    pub grid_from_robot: Pose2,
    /// JᵀJ of the point residuals (unweighted by w_o/√N: per point, summed).
    pub information: [[f64; 3]; 3],
    pub mean_probability: f64,
}

struct Eval {
    cost: f64,
    h: [[f64; 3]; 3],
    g: [f64; 3],
    h_points: [[f64; 3]; 3],
    mean_p: f64,
}

fn evaluate(view: &ProbabilityView<'_>, pose: &Pose2, prior: &Pose2, points: &[[f32; 2]], o: &RefineOptions) -> Eval {
    let n = points.len().max(1) as f64;
    let wp2 = o.occupied_space_weight * o.occupied_space_weight / n;
    let (s, c) = pose.theta_rad.sin_cos();
    let mut h = [[0.0; 3]; 3];
    let mut g = [0.0; 3];
    let mut cost = 0.0;
    let mut sum_p = 0.0;
    for p in points {
        let (px, py) = (f64::from(p[0]), f64::from(p[1]));
        let x = pose.x_m + c * px - s * py;
        let y = pose.y_m + s * px + c * py;
        let (v, gx, gy) = view.interpolate(x, y);
        sum_p += v;
        let res = 1.0 - v;
        // d(res)/d(x, y, θ) = -∇P · d(point)/d(pose)
        let j = [-gx, -gy, -(gx * (-s * px - c * py) + gy * (c * px - s * py))];
        for a in 0..3 {
            g[a] += wp2 * j[a] * res;
            for b in 0..3 {
                h[a][b] += j[a] * j[b];
            }
        }
        cost += wp2 * res * res;
    }
    let h_points = h;
    for row in &mut h {
        for v in row.iter_mut() {
            *v *= wp2;
        }
    }
    let (wt2, wr2) = (o.translation_weight * o.translation_weight, o.rotation_weight * o.rotation_weight);
    let d = [pose.x_m - prior.x_m, pose.y_m - prior.y_m, normalize_angle(pose.theta_rad - prior.theta_rad)];
    cost += wt2 * (d[0] * d[0] + d[1] * d[1]) + wr2 * d[2] * d[2];
    g[0] += wt2 * d[0];
    g[1] += wt2 * d[1];
    g[2] += wr2 * d[2];
    h[0][0] += wt2;
    h[1][1] += wt2;
    h[2][2] += wr2;
    Eval { cost, h, g, h_points, mean_p: sum_p / n }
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
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

/// Refines `start` (grid frame) with priors toward `prior`.
#[must_use]
pub fn refine(view: &ProbabilityView<'_>, start: &Pose2, prior: &Pose2, points_robot_m: &[[f32; 2]], options: &RefineOptions) -> Refined {
    let mut pose = *start;
    let mut cur = evaluate(view, &pose, prior, points_robot_m, options);
    let mut lambda = 1e-4;
    for _ in 0..options.max_iterations {
        let mut a = cur.h;
        for (i, row) in a.iter_mut().enumerate() {
            row[i] *= 1.0 + lambda;
        }
        let Some(step) = solve3(&a, &[-cur.g[0], -cur.g[1], -cur.g[2]]) else {
            break;
        };
        let cand = Pose2::new(pose.x_m + step[0], pose.y_m + step[1], pose.theta_rad + step[2]);
        let next = evaluate(view, &cand, prior, points_robot_m, options);
        if next.cost < cur.cost {
            pose = cand;
            cur = next;
            lambda = (lambda * 0.1).max(1e-7);
            if step[0].hypot(step[1]) < 1e-5 && step[2].abs() < 1e-5 {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e3 {
                break;
            }
        }
    }
    Refined { grid_from_robot: pose, information: cur.h_points, mean_probability: cur.mean_p }
}
