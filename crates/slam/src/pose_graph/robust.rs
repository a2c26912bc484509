//! Robust kernels for pose-graph constraints.
//!
//! A kernel maps the squared Mahalanobis error `s = eᵀ Ω e` of a constraint to a cost
//! `ρ(s)`; the solver minimises `Σ ρ(sᵢ)` by iteratively reweighted least squares with the
//! weight `ρ'(s)`. Loop closures get a robust kernel so that one wrong match cannot bend
//! the whole map; local SLAM constraints are trusted (`None`).

use serde::{Deserialize, Serialize};

/// Robust kernel applied to a constraint's squared Mahalanobis error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RobustKernel {
    /// Plain least squares.
    #[default]
    None,
    /// Quadratic up to `delta` (in units of the whitened error), linear beyond.
    Huber { delta: f64 },
    /// `c² ln(1 + s / c²)`: redescending-ish, strongly down-weights gross outliers.
    Cauchy { c: f64 },
}

impl RobustKernel {
    /// The robust cost `ρ(s)` of a squared whitened error `s >= 0`.
    #[must_use]
    pub fn cost(&self, squared_error: f64) -> f64 {
        let s = squared_error.max(0.0);
        match *self {
            Self::None => s,
            Self::Huber { delta } => {
                let d = delta.abs();
                if s <= d * d {
                    s
                } else {
                    2.0 * d * s.sqrt() - d * d
                }
            }
            Self::Cauchy { c } => {
                let c2 = c * c;
                if c2 <= 0.0 { s } else { c2 * (s / c2).ln_1p() }
            }
        }
    }

    /// The IRLS weight `ρ'(s)` in `(0, 1]`.
    #[must_use]
    pub fn weight(&self, squared_error: f64) -> f64 {
        let s = squared_error.max(0.0);
        match *self {
            Self::None => 1.0,
            Self::Huber { delta } => {
                let d = delta.abs();
                if s <= d * d { 1.0 } else { d / s.sqrt() }
            }
            Self::Cauchy { c } => {
                let c2 = c * c;
                if c2 <= 0.0 { 1.0 } else { 1.0 / (1.0 + s / c2) }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_match_numeric_derivative_of_cost() {
        for kernel in [
            RobustKernel::None,
            RobustKernel::Huber { delta: 1.5 },
            RobustKernel::Cauchy { c: 2.0 },
        ] {
            for s in [0.1, 1.0, 4.0, 25.0, 400.0] {
                let h = 1e-6 * s;
                let numeric = (kernel.cost(s + h) - kernel.cost(s - h)) / (2.0 * h);
                assert!(
                    (numeric - kernel.weight(s)).abs() < 1e-5,
                    "{kernel:?} at {s}: {numeric} vs {}",
                    kernel.weight(s)
                );
            }
        }
    }

    #[test]
    fn robust_kernels_down_weight_large_errors() {
        let huber = RobustKernel::Huber { delta: 1.0 };
        let cauchy = RobustKernel::Cauchy { c: 1.0 };
        assert!((huber.weight(0.5) - 1.0).abs() < 1e-12);
        assert!(huber.weight(100.0) < 0.11);
        assert!(cauchy.weight(100.0) < 0.01);
        assert!(huber.cost(100.0) < 100.0);
    }
}
