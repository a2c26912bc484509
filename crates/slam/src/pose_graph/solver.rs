//! Levenberg-Marquardt on the pose graph's normal equations with faer's sparse Cholesky.
//!
//! Each iteration linearises every active constraint, reweights it with its robust kernel
//! (IRLS), assembles the lower triangle of `H = Σ Jᵀ w Ω J` and `g = Σ Jᵀ w Ω e` as 3x3
//! blocks, damps the diagonal (`H_ii (1 + λ)`, Marquardt scaling) and solves `H δ = −g`.
//! The sparsity pattern and the symbolic factorisation (AMD ordering) are computed once per
//! call and reused by every iteration. After convergence, loop closures whose squared error
//! stays above `outlier_squared_error` are deactivated and the graph is solved again.

use super::factor::{self, Mat3};
use super::{ConstraintId, ConstraintKind, PoseGraph, PoseGraphError};
use crate::pose::{Pose2, normalize_angle};
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat};
use faer::{Mat, Side};
use serde::{Deserialize, Serialize};

/// Solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverOptions {
    /// Levenberg-Marquardt iterations per solve.
    pub max_iterations: u32,
    /// Initial damping λ (relative to the diagonal of `H`).
    pub initial_lambda: f64,
    /// Stop when an accepted step lowers the cost by less than this fraction.
    pub relative_cost_tolerance: f64,
    /// Loop closures whose squared Mahalanobis error `eᵀ Ω e` exceeds this after a solve are
    /// deactivated (consistency check); `0` disables rejection.
    pub outlier_squared_error: f64,
    /// How many reject-and-resolve rounds at most.
    pub max_rejection_rounds: u32,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            initial_lambda: 1e-4,
            relative_cost_tolerance: 1e-6,
            outlier_squared_error: 0.0,
            max_rejection_rounds: 3,
        }
    }
}

/// What one optimisation did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OptimizationReport {
    pub iterations: u32,
    pub initial_cost: f64,
    pub final_cost: f64,
    /// Loop closures deactivated by the consistency check in this call.
    pub rejected: Vec<ConstraintId>,
    pub num_variables: usize,
    pub num_active_constraints: usize,
}

/// Optimises `graph` in place.
pub fn optimize(
    graph: &mut PoseGraph,
    options: &SolverOptions,
) -> Result<OptimizationReport, PoseGraphError> {
    let mut report = OptimizationReport::default();
    let mut first = true;
    for _round in 0..=options.max_rejection_rounds {
        let (initial, final_cost, iterations, vars, active) = levenberg_marquardt(graph, options)?;
        if first {
            report.initial_cost = initial;
            first = false;
        }
        report.final_cost = final_cost;
        report.iterations += iterations;
        report.num_variables = vars;
        report.num_active_constraints = active;
        if options.outlier_squared_error <= 0.0 {
            break;
        }
        let mut rejected_now = Vec::new();
        for (i, c) in graph.constraints.iter().enumerate() {
            if !c.active || c.kind != ConstraintKind::LoopClosure {
                continue;
            }
            let (Some(a), Some(b)) = (graph.pose(c.from), graph.pose(c.to)) else {
                continue;
            };
            let s = factor::squared_mahalanobis(
                &factor::residual(&a, &b, &c.from_from_to),
                &c.information,
            );
            if s > options.outlier_squared_error {
                tracing::debug!(
                    from = c.from.0,
                    to = c.to.0,
                    squared_error = s,
                    iterations,
                    "loop closure rejected by the consistency check"
                );
                rejected_now.push(ConstraintId(u32::try_from(i).unwrap_or(u32::MAX)));
            }
        }
        if rejected_now.is_empty() {
            break;
        }
        for id in &rejected_now {
            graph.set_active(*id, false);
        }
        report.rejected.extend(rejected_now);
    }
    Ok(report)
}

fn total_cost(graph: &PoseGraph, poses: &[Pose2], active: &[usize]) -> f64 {
    active
        .iter()
        .map(|&i| {
            let c = &graph.constraints[i];
            let r = factor::residual(
                &poses[c.from.0 as usize],
                &poses[c.to.0 as usize],
                &c.from_from_to,
            );
            c.kernel
                .cost(factor::squared_mahalanobis(&r, &c.information))
        })
        .sum()
}

const FIXED: usize = usize::MAX;

/// Pushes the lower-triangle entries of a 3x3 block at block row `p`, block column `q`
/// (`block[r][c]` is the entry at `(3p + r, 3q + c)` of the full matrix).
fn push_block(
    p: usize,
    q: usize,
    block: &Mat3,
    pairs: Option<&mut Vec<Pair<usize, usize>>>,
    values: &mut Vec<f64>,
) {
    let mut pairs = pairs;
    for (r, row) in block.iter().enumerate() {
        for (c, value) in row.iter().enumerate() {
            let (gr, gc) = (3 * p + r, 3 * q + c);
            let (gr, gc) = if gr >= gc { (gr, gc) } else { continue };
            if let Some(pairs) = pairs.as_deref_mut() {
                pairs.push(Pair { row: gr, col: gc });
            }
            values.push(*value);
        }
    }
}

fn transpose(m: &Mat3) -> Mat3 {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[j][i]))
}

/// Returns `(initial_cost, final_cost, iterations, variables, active constraints)`.
fn levenberg_marquardt(
    graph: &mut PoseGraph,
    options: &SolverOptions,
) -> Result<(f64, f64, u32, usize, usize), PoseGraphError> {
    let mut var_of = vec![FIXED; graph.vertices.len()];
    let mut num_vars = 0usize;
    for (i, v) in graph.vertices.iter().enumerate() {
        if !v.fixed {
            var_of[i] = num_vars;
            num_vars += 1;
        }
    }
    let active: Vec<usize> = graph
        .constraints
        .iter()
        .enumerate()
        .filter(|(_, c)| {
            c.active && (var_of[c.from.0 as usize] != FIXED || var_of[c.to.0 as usize] != FIXED)
        })
        .map(|(i, _)| i)
        .collect();
    let mut poses: Vec<Pose2> = graph.vertices.iter().map(|v| v.pose).collect();
    let initial_cost = total_cost(graph, &poses, &active);
    if num_vars == 0 || active.is_empty() {
        return Ok((initial_cost, initial_cost, 0, num_vars, active.len()));
    }
    let dim = 3 * num_vars;
    let mut cost = initial_cost;
    let mut lambda = options.initial_lambda.max(1e-12);
    let mut pattern: Option<(
        SymbolicSparseColMat<usize>,
        Argsort<usize>,
        SymbolicLlt<usize>,
    )> = None;
    let mut iterations = 0u32;
    let mut values: Vec<f64> = Vec::new();
    let mut pairs: Vec<Pair<usize, usize>> = Vec::new();
    let mut gradient = vec![0.0; dim];
    let mut hessian_diag = vec![0.0; dim];

    'outer: while iterations < options.max_iterations {
        iterations += 1;
        values.clear();
        gradient.iter_mut().for_each(|g| *g = 0.0);
        hessian_diag.iter_mut().for_each(|d| *d = 0.0);
        let record_pattern = pattern.is_none();
        for &i in &active {
            let c = &graph.constraints[i];
            let (ia, ib) = (c.from.0 as usize, c.to.0 as usize);
            let lin = factor::linearize(&poses[ia], &poses[ib], &c.from_from_to);
            let s = factor::squared_mahalanobis(&lin.residual, &c.information);
            let w = c.kernel.weight(s);
            let omega: Mat3 = c.information.map(|row| row.map(|v| v * w));
            let (pa, pb) = (var_of[ia], var_of[ib]);
            for (p, jac) in [(pa, &lin.jacobian_a), (pb, &lin.jacobian_b)] {
                if p == FIXED {
                    continue;
                }
                let h = factor::at_b_c(jac, &omega, jac);
                let g = factor::at_b_v(jac, &omega, &lin.residual);
                for k in 0..3 {
                    gradient[3 * p + k] += g[k];
                    hessian_diag[3 * p + k] += h[k][k];
                }
                push_block(p, p, &h, record_pattern.then_some(&mut pairs), &mut values);
            }
            if pa != FIXED && pb != FIXED {
                let hab = factor::at_b_c(&lin.jacobian_a, &omega, &lin.jacobian_b);
                if pa > pb {
                    push_block(
                        pa,
                        pb,
                        &hab,
                        record_pattern.then_some(&mut pairs),
                        &mut values,
                    );
                } else {
                    push_block(
                        pb,
                        pa,
                        &transpose(&hab),
                        record_pattern.then_some(&mut pairs),
                        &mut values,
                    );
                }
            }
        }
        let num_constraint_values = values.len();
        if record_pattern {
            for k in 0..dim {
                pairs.push(Pair { row: k, col: k });
            }
            let (symbolic, argsort) = SymbolicSparseColMat::try_new_from_indices(dim, dim, &pairs)
                .map_err(|e| PoseGraphError::LinearAlgebra(format!("pattern: {e:?}")))?;
            let llt_symbolic = SymbolicLlt::try_new(symbolic.as_ref(), Side::Lower)
                .map_err(|e| PoseGraphError::LinearAlgebra(format!("symbolic Cholesky: {e:?}")))?;
            pattern = Some((symbolic, argsort, llt_symbolic));
            pairs = Vec::new();
        }
        let Some((symbolic, argsort, llt_symbolic)) = pattern.as_ref() else {
            return Err(PoseGraphError::LinearAlgebra(
                "missing sparsity pattern".into(),
            ));
        };
        // Try damped steps until one lowers the cost.
        loop {
            values.truncate(num_constraint_values);
            values.extend(hessian_diag.iter().map(|d| lambda * d + 1e-9));
            let h = SparseColMat::new_from_argsort(symbolic.clone(), argsort, &values)
                .map_err(|e| PoseGraphError::LinearAlgebra(format!("assembly: {e:?}")))?;
            let step =
                match Llt::try_new_with_symbolic(llt_symbolic.clone(), h.as_ref(), Side::Lower) {
                    Ok(llt) => {
                        let mut rhs = Mat::<f64>::from_fn(dim, 1, |r, _| -gradient[r]);
                        llt.solve_in_place(rhs.as_mut());
                        Some(rhs)
                    }
                    Err(_) => None, // not positive definite at this damping: damp more
                };
            if let Some(step) = step {
                let candidate: Vec<Pose2> = poses
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        let v = var_of[i];
                        if v == FIXED {
                            *p
                        } else {
                            Pose2 {
                                x_m: p.x_m + step[(3 * v, 0)],
                                y_m: p.y_m + step[(3 * v + 1, 0)],
                                theta_rad: normalize_angle(p.theta_rad + step[(3 * v + 2, 0)]),
                            }
                        }
                    })
                    .collect();
                let new_cost = total_cost(graph, &candidate, &active);
                if new_cost.is_finite() && new_cost <= cost {
                    let decrease = cost - new_cost;
                    poses = candidate;
                    let previous = cost;
                    cost = new_cost;
                    lambda = (lambda / 3.0).max(1e-12);
                    if decrease <= options.relative_cost_tolerance * previous.max(f64::MIN_POSITIVE)
                    {
                        break 'outer;
                    }
                    break;
                }
            }
            lambda *= 4.0;
            if lambda > 1e10 {
                break 'outer;
            }
        }
    }
    for (v, p) in graph.vertices.iter_mut().zip(poses) {
        v.pose = p;
    }
    Ok((initial_cost, cost, iterations, num_vars, active.len()))
}
