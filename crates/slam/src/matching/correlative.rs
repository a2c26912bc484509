//! Correlative scan matching, coarse to fine (Olson 2009; Hess et al. 2016): an exhaustive
//! search over a window of translations (on the grid lattice) and rotations (step chosen so
//! the farthest points move by about one cell), scored by the mean occupancy probability
//! at the scan points.
//!
//! Two resolutions: a coarse lattice of 2 × 2-cell blocks scored by the maximum over each
//! block (an upper bound of every fine candidate it contains), then fine candidates of the
//! best blocks in order, stopping once no remaining block can beat the best fine score.
//! The result is the exact optimum of the fine lattice at a fraction of the cost.

use crate::likelihood::ProbabilityView;
use crate::pose::Pose2;
use serde::{Deserialize, Serialize};

/// Search window and penalties.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CorrelativeOptions {
    /// Half-width of the translation window around the prediction (0 disables the search).
    pub linear_window_m: f64,
    /// Half-width of the rotation window around the prediction.
    pub angular_window_rad: f64,
    /// Score multiplier exp(-w·|Δt|) that breaks ties toward the prediction (1/m).
    pub translation_delta_cost_weight: f64,
    /// Score multiplier exp(-w·|Δθ|) (1/rad).
    pub rotation_delta_cost_weight: f64,
}

impl Default for CorrelativeOptions {
    fn default() -> Self {
        Self {
            linear_window_m: 0.1,
            angular_window_rad: 0.1,
            translation_delta_cost_weight: 0.5,
            rotation_delta_cost_weight: 0.5,
        }
    }
}

/// Best pose of the search and its mean probability.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrelativeResult {
    pub grid_from_robot: Pose2,
    pub score: f64,
}

/// Angular step so that a point at `range_m` moves by at most one cell of `resolution_m`.
#[must_use]
pub fn angular_step_rad(resolution_m: f64, range_m: f64) -> f64 {
    let d = range_m.max(resolution_m * 2.0);
    (1.0 - resolution_m * resolution_m / (2.0 * d * d))
        .clamp(-1.0, 1.0)
        .acos()
}

/// Searches around `initial` (grid frame). `points_robot_m` must not be empty.
#[must_use]
pub fn search(
    view: &ProbabilityView<'_>,
    initial: &Pose2,
    points_robot_m: &[[f32; 2]],
    options: &CorrelativeOptions,
) -> CorrelativeResult {
    let n = points_robot_m.len();
    if n == 0 || options.linear_window_m <= 0.0 && options.angular_window_rad <= 0.0 {
        return CorrelativeResult {
            grid_from_robot: *initial,
            score: 0.0,
        };
    }
    let r = view.grid().resolution_m();
    let inv_r = 1.0 / r;
    // Range that sets the angular step: the 90th percentile, so a few far points do not
    // multiply the number of rotations.
    let mut ranges: Vec<f64> = points_robot_m
        .iter()
        .map(|p| f64::from(p[0]).hypot(f64::from(p[1])))
        .collect();
    let k90 = (ranges.len() * 9 / 10).min(ranges.len() - 1);
    ranges.select_nth_unstable_by(k90, f64::total_cmp);
    let step = angular_step_rad(r, ranges[k90]);
    let num_angles = if options.angular_window_rad > 0.0 {
        (options.angular_window_rad / step).ceil() as i32
    } else {
        0
    };
    let w = (options.linear_window_m * inv_r).ceil() as i32;

    // Points of each rotation, in integer cells at the initial translation.
    let mut rotated: Vec<Vec<(i32, i32)>> = Vec::with_capacity((2 * num_angles + 1) as usize);
    for k in -num_angles..=num_angles {
        let theta = initial.theta_rad + f64::from(k) * step;
        let (s, c) = theta.sin_cos();
        rotated.push(
            points_robot_m
                .iter()
                .map(|p| {
                    let (px, py) = (f64::from(p[0]), f64::from(p[1]));
                    let x = (initial.x_m + c * px - s * py) * inv_r;
                    let y = (initial.y_m + s * px + c * py) * inv_r;
                    (x.floor() as i32, y.floor() as i32)
                })
                .collect(),
        );
    }
    let penalty = |k: i32, dx: i32, dy: i32| -> f64 {
        let dt = f64::from(dx).hypot(f64::from(dy)) * r;
        let da = f64::from(k).abs() * step;
        (-(options.translation_delta_cost_weight * dt + options.rotation_delta_cost_weight * da))
            .exp()
    };

    // Coarse blocks: origin (ox, oy) covers offsets {ox, ox+1} × {oy, oy+1} within [-w, w].
    struct Block {
        angle: usize,
        ox: i32,
        oy: i32,
        bound: f64,
    }
    let mut blocks = Vec::new();
    for (ai, pts) in rotated.iter().enumerate() {
        let k = ai as i32 - num_angles;
        let mut ox = -w;
        while ox <= w {
            let mut oy = -w;
            while oy <= w {
                let x1 = if ox < w { 1 } else { 0 };
                let y1 = if oy < w { 1 } else { 0 };
                let mut sum = 0.0f32;
                for &(px, py) in pts {
                    let (bx, by) = (px + ox, py + oy);
                    let mut m = view.cell(bx, by);
                    if x1 == 1 {
                        m = m.max(view.cell(bx + 1, by));
                    }
                    if y1 == 1 {
                        m = m.max(view.cell(bx, by + 1));
                        if x1 == 1 {
                            m = m.max(view.cell(bx + 1, by + 1));
                        }
                    }
                    sum += m;
                }
                // Closest child to the prediction bounds the penalty from above.
                let cx = if ox <= 0 && ox + x1 >= 0 {
                    0
                } else {
                    ox.abs().min((ox + x1).abs())
                };
                let cy = if oy <= 0 && oy + y1 >= 0 {
                    0
                } else {
                    oy.abs().min((oy + y1).abs())
                };
                blocks.push(Block {
                    angle: ai,
                    ox,
                    oy,
                    bound: f64::from(sum) / n as f64 * penalty(k, cx, cy),
                });
                oy += 2;
            }
            ox += 2;
        }
    }
    blocks.sort_by(|a, b| b.bound.total_cmp(&a.bound));

    let mut best = (f64::NEG_INFINITY, num_angles as usize, 0, 0, 0.0);
    for b in &blocks {
        if b.bound <= best.0 {
            break;
        }
        let k = b.angle as i32 - num_angles;
        let pts = &rotated[b.angle];
        for dx in b.ox..=(b.ox + 1).min(w) {
            for dy in b.oy..=(b.oy + 1).min(w) {
                let sum: f32 = pts
                    .iter()
                    .map(|&(px, py)| view.cell(px + dx, py + dy))
                    .sum();
                let raw = f64::from(sum) / n as f64;
                let score = raw * penalty(k, dx, dy);
                if score > best.0 {
                    best = (score, b.angle, dx, dy, raw);
                }
            }
        }
    }
    let k = best.1 as i32 - num_angles;
    CorrelativeResult {
        grid_from_robot: Pose2::new(
            initial.x_m + f64::from(best.2) * r,
            initial.y_m + f64::from(best.3) * r,
            initial.theta_rad + f64::from(k) * step,
        ),
        score: best.4,
    }
}
