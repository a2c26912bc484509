//! The multi-robot task split (origin paper, Eqs. 2-7): the mapping task is divided into
//! sub-tasks (here: frontiers), and each robot gets at most one sub-task so that the total
//! cost is minimal,
//!
//! ```text
//! minimise  Σ_i Σ_j c_ij x_ij   subject to  Σ_j x_ij ≤ 1 (robot i),  Σ_i x_ij ≤ 1 (task j),
//!           x_ij ∈ {0, 1},  as many pairs as possible,
//! c_ij = w_d · path_cost(robot i → frontier j) − w_g · gain_j     (metres against m²)
//! ```
//!
//! a linear assignment problem, solved exactly by the Kuhn-Munkres (Hungarian) algorithm of
//! the `pathfinding` crate (`kuhn_munkres_min`, O(n³)). Pairs with no path are infeasible:
//! the solver first maximises the number of feasible pairs, then minimises their cost.
//! When there are more robots than frontiers, further rounds give the robots left over a
//! frontier already taken, with its gain discounted for every robot already sent there.

use super::frontier::Frontier;
use super::search::DistanceField;
use super::{ExploreError, non_negative};
use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;
use serde::{Deserialize, Serialize};

/// Weights of the assignment cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskWeights {
    /// Cost per metre of (costmap-weighted) path.
    pub distance_weight_per_m: f64,
    /// Cost removed per m² of expected information gain.
    pub gain_weight_per_m2: f64,
    /// A frontier's gain is multiplied by this for every robot already assigned to it
    /// (only used when robots outnumber frontiers).
    pub shared_gain_factor: f64,
}

impl Default for TaskWeights {
    fn default() -> Self {
        Self {
            distance_weight_per_m: 1.0,
            gain_weight_per_m2: 0.3,
            shared_gain_factor: 0.3,
        }
    }
}

impl TaskWeights {
    pub fn validate(&self) -> Result<(), ExploreError> {
        non_negative("distance_weight_per_m", self.distance_weight_per_m)?;
        non_negative("gain_weight_per_m2", self.gain_weight_per_m2)?;
        non_negative("shared_gain_factor", self.shared_gain_factor)?;
        if self.shared_gain_factor > 1.0 {
            return Err(ExploreError::InvalidParameter {
                name: "shared_gain_factor",
                reason: format!("must be in [0, 1], got {}", self.shared_gain_factor),
            });
        }
        Ok(())
    }

    /// The cost of sending a robot along a path of `path_cost` to a frontier with
    /// `gain_m2` of expected gain.
    #[must_use]
    pub fn cost(&self, path_cost: f64, gain_m2: f64) -> f64 {
        self.distance_weight_per_m * path_cost - self.gain_weight_per_m2 * gain_m2
    }
}

/// A rows × columns matrix of costs, `None` for infeasible pairs (row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct CostMatrix {
    pub rows: usize,
    pub columns: usize,
    pub costs: Vec<Option<f64>>,
}

impl CostMatrix {
    /// A matrix from row-major entries; non-finite costs count as infeasible.
    pub fn new(rows: usize, columns: usize, costs: Vec<Option<f64>>) -> Result<Self, ExploreError> {
        if costs.len() != rows * columns {
            return Err(ExploreError::GridMismatch(format!(
                "cost matrix of {rows} × {columns} needs {} entries, got {}",
                rows * columns,
                costs.len()
            )));
        }
        let costs = costs
            .into_iter()
            .map(|c| c.filter(|v| v.is_finite()))
            .collect();
        Ok(Self {
            rows,
            columns,
            costs,
        })
    }

    #[must_use]
    pub fn at(&self, row: usize, column: usize) -> Option<f64> {
        self.costs[row * self.columns + column]
    }
}

/// Costs of every (robot, frontier) pair from the robots' distance fields (None for a
/// robot without a field, e.g. one whose start cell is blocked).
#[must_use]
pub fn cost_matrix(
    fields: &[Option<&DistanceField>],
    frontiers: &[Frontier],
    weights: &TaskWeights,
) -> CostMatrix {
    let mut costs = Vec::with_capacity(fields.len() * frontiers.len());
    for field in fields {
        for f in frontiers {
            costs.push(
                field
                    .and_then(|d| d.cost(f.representative))
                    .map(|c| weights.cost(c, f.gain_m2)),
            );
        }
    }
    CostMatrix {
        rows: fields.len(),
        columns: frontiers.len(),
        costs,
    }
}

/// Costs are solved in integer units of this (the Hungarian algorithm needs an exact,
/// totally ordered type; a millimetre of path is far below anything that matters).
const COST_QUANTUM: f64 = 1e-3;
/// Bound on quantised costs, and the price of an infeasible pair: any number of feasible
/// pairs, summed, stays below one infeasible pair (for up to 1000 × 1000 matrices).
const MAX_QUANTISED: i64 = 1_000_000_000_000;
const INFEASIBLE: i64 = 1_000_000_000_000_000;
/// Largest side the solver accepts (O(n³), and the bound that keeps the sums in i64).
pub const MAX_ASSIGNMENT_SIDE: usize = 1000;

fn quantise(c: Option<f64>) -> i64 {
    match c {
        Some(v) => {
            ((v / COST_QUANTUM).round()).clamp(-(MAX_QUANTISED as f64), MAX_QUANTISED as f64) as i64
        }
        None => INFEASIBLE,
    }
}

/// One robot's share of the solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Assignment {
    /// The assigned column (frontier), None when no feasible one was left.
    pub column: Option<usize>,
    /// Its cost (None with no column).
    pub cost: Option<f64>,
}

/// Minimum-cost assignment of rows (robots) to distinct columns (frontiers): the maximum
/// number of feasible pairs, and among those the least total cost. Works for any shape
/// (more rows than columns leaves rows unassigned, and vice versa).
pub fn assign_min_cost(matrix: &CostMatrix) -> Result<Vec<Assignment>, ExploreError> {
    let (r, c) = (matrix.rows, matrix.columns);
    let none = Assignment {
        column: None,
        cost: None,
    };
    if r == 0 || c == 0 {
        return Ok(vec![none; r]);
    }
    if r.max(c) > MAX_ASSIGNMENT_SIDE {
        return Err(ExploreError::InvalidParameter {
            name: "cost matrix",
            reason: format!("at most {MAX_ASSIGNMENT_SIDE} rows and columns, got {r} × {c}"),
        });
    }
    let mut column_of_row = vec![None; r];
    if r <= c {
        let m = Matrix::from_fn(r, c, |(i, j)| quantise(matrix.at(i, j)));
        let (_, cols) = kuhn_munkres_min(&m);
        for (i, j) in cols.into_iter().enumerate() {
            column_of_row[i] = Some(j);
        }
    } else {
        let m = Matrix::from_fn(c, r, |(j, i)| quantise(matrix.at(i, j)));
        let (_, rows) = kuhn_munkres_min(&m);
        for (j, i) in rows.into_iter().enumerate() {
            column_of_row[i] = Some(j);
        }
    }
    Ok(column_of_row
        .into_iter()
        .enumerate()
        .map(
            |(i, j)| match j.and_then(|j| matrix.at(i, j).map(|v| (j, v))) {
                Some((j, v)) => Assignment {
                    column: Some(j),
                    cost: Some(v),
                },
                None => none,
            },
        )
        .collect())
}

/// The task split for robots × frontiers: one Hungarian round, then (when robots are
/// left over and frontiers exist) further rounds over all frontiers for the remaining
/// robots, each frontier's gain discounted by `shared_gain_factor` per robot already sent
/// there. `extra_cost(robot, frontier)` is added to every cost (e.g. a bonus for keeping
/// the current goal, or a penalty).
pub fn split_tasks(
    fields: &[Option<&DistanceField>],
    frontiers: &[Frontier],
    weights: &TaskWeights,
    extra_cost: impl Fn(usize, usize) -> f64,
) -> Result<Vec<Assignment>, ExploreError> {
    weights.validate()?;
    let mut result = vec![
        Assignment {
            column: None,
            cost: None,
        };
        fields.len()
    ];
    let mut sent = vec![0u32; frontiers.len()];
    let mut open: Vec<usize> = (0..fields.len()).collect();
    while !open.is_empty() && !frontiers.is_empty() {
        let mut costs = Vec::with_capacity(open.len() * frontiers.len());
        for &i in &open {
            for (j, f) in frontiers.iter().enumerate() {
                let gain = f.gain_m2 * weights.shared_gain_factor.powi(sent[j] as i32);
                costs.push(
                    fields[i]
                        .and_then(|d| d.cost(f.representative))
                        .map(|c| weights.cost(c, gain) + extra_cost(i, j)),
                );
            }
        }
        let matrix = CostMatrix::new(open.len(), frontiers.len(), costs)?;
        let round = assign_min_cost(&matrix)?;
        let mut next = Vec::new();
        let mut progressed = false;
        for (k, a) in round.into_iter().enumerate() {
            let i = open[k];
            match a.column {
                Some(j) => {
                    result[i] = a;
                    sent[j] += 1;
                    progressed = true;
                }
                None => next.push(i),
            }
        }
        if !progressed {
            break;
        }
        open = next;
    }
    Ok(result)
}

/// A robot on its own (cut off from the master): the frontier of least cost for it alone,
/// the same cost as the task split uses. None when no frontier is reachable.
#[must_use]
pub fn best_frontier(
    field: &DistanceField,
    frontiers: &[Frontier],
    weights: &TaskWeights,
) -> Option<usize> {
    frontiers
        .iter()
        .enumerate()
        .filter_map(|(j, f)| {
            field
                .cost(f.representative)
                .map(|c| (j, weights.cost(c, f.gain_m2)))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(j, _)| j)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// All injective maps from the smaller side into the larger, scored as the solver
    /// scores them: (number of infeasible pairs, total feasible cost).
    fn brute_force(m: &CostMatrix) -> (usize, f64) {
        fn rec(
            m: &CostMatrix,
            row: usize,
            used: &mut Vec<bool>,
            transpose: bool,
            acc: (usize, f64),
            best: &mut (usize, f64),
        ) {
            let (n_small, n_large) = if transpose {
                (m.columns, m.rows)
            } else {
                (m.rows, m.columns)
            };
            if row == n_small {
                if acc.0 < best.0 || (acc.0 == best.0 && acc.1 < best.1) {
                    *best = acc;
                }
                return;
            }
            for k in 0..n_large {
                if used[k] {
                    continue;
                }
                used[k] = true;
                let c = if transpose {
                    m.at(k, row)
                } else {
                    m.at(row, k)
                };
                let next = match c {
                    Some(v) => (acc.0, acc.1 + v),
                    None => (acc.0 + 1, acc.1),
                };
                rec(m, row + 1, used, transpose, next, best);
                used[k] = false;
            }
        }
        let transpose = m.rows > m.columns;
        let mut best = (usize::MAX, f64::INFINITY);
        let mut used = vec![false; m.rows.max(m.columns)];
        rec(m, 0, &mut used, transpose, (0, 0.0), &mut best);
        best
    }

    fn matrix() -> impl Strategy<Value = CostMatrix> {
        (1usize..=5, 1usize..=5).prop_flat_map(|(r, c)| {
            proptest::collection::vec(
                prop_oneof![1 => Just(None), 4 => (-50.0..50.0f64).prop_map(Some)],
                r * c,
            )
            .prop_map(move |costs| CostMatrix::new(r, c, costs).unwrap())
        })
    }

    proptest! {
        #[test]
        fn hungarian_matches_brute_force(m in matrix()) {
            let a = assign_min_cost(&m).unwrap();
            prop_assert_eq!(a.len(), m.rows);
            // Distinct columns.
            let mut cols: Vec<usize> = a.iter().filter_map(|x| x.column).collect();
            let n = cols.len();
            cols.sort_unstable();
            cols.dedup();
            prop_assert_eq!(cols.len(), n);
            let infeasible = m.rows.min(m.columns) - n;
            let total: f64 = a.iter().filter_map(|x| x.cost).sum();
            let (bf_infeasible, bf_total) = brute_force(&m);
            prop_assert_eq!(infeasible, bf_infeasible);
            // Quantisation: at most half a quantum per entry.
            prop_assert!((total - bf_total).abs() <= 5.0 * COST_QUANTUM, "{} vs {}", total, bf_total);
            for (i, x) in a.iter().enumerate() {
                if let Some(j) = x.column {
                    prop_assert_eq!(x.cost, m.at(i, j));
                }
            }
        }
    }

    #[test]
    fn known_example_and_shapes() {
        // Rows: robots; columns: frontiers. Optimal: 0->1, 1->0, 2->2 (total 3).
        let m = CostMatrix::new(
            3,
            3,
            vec![
                Some(4.0),
                Some(1.0),
                Some(3.0),
                Some(2.0),
                Some(0.0),
                Some(5.0),
                Some(3.0),
                Some(2.0),
                Some(2.0),
            ],
        )
        .unwrap();
        let a = assign_min_cost(&m).unwrap();
        let cols: Vec<_> = a.iter().map(|x| x.column).collect();
        assert_eq!(cols, vec![Some(1), Some(0), Some(2)]);
        // More robots than frontiers: one robot is left without.
        let m = CostMatrix::new(3, 1, vec![Some(5.0), Some(1.0), Some(3.0)]).unwrap();
        let cols: Vec<_> = assign_min_cost(&m)
            .unwrap()
            .iter()
            .map(|x| x.column)
            .collect();
        assert_eq!(cols, vec![None, Some(0), None]);
        // An infeasible pair is avoided even when it would be "cheap" otherwise.
        let m = CostMatrix::new(2, 2, vec![None, Some(100.0), Some(1.0), Some(1.0)]).unwrap();
        let cols: Vec<_> = assign_min_cost(&m)
            .unwrap()
            .iter()
            .map(|x| x.column)
            .collect();
        assert_eq!(cols, vec![Some(1), Some(0)]);
        // Empty sides.
        assert_eq!(
            assign_min_cost(&CostMatrix::new(2, 0, vec![]).unwrap()).unwrap(),
            vec![
                Assignment {
                    column: None,
                    cost: None
                };
                2
            ]
        );
        assert!(CostMatrix::new(2, 2, vec![Some(1.0)]).is_err());
    }
}
