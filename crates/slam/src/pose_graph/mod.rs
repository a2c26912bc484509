//! Sparse SE(2) pose graph: vertices are poses (trajectory nodes and sub-maps), edges are
//! relative-pose constraints with information matrices and robust kernels.
//!
//! The graph is solved by Levenberg-Marquardt on the normal equations, factorised with
//! faer's sparse Cholesky (see [`solver`]). Vertices marked `fixed` fix the gauge.

pub mod distance;
pub mod factor;
pub mod robust;
pub mod solver;

use crate::pose::Pose2;
pub use factor::{Mat3, Vec3};
pub use robust::RobustKernel;
pub use solver::{OptimizationReport, SolverOptions};

/// Index of a vertex in a [`PoseGraph`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VertexId(pub u32);

/// Index of a constraint in a [`PoseGraph`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ConstraintId(pub u32);

/// Where a constraint came from; loop closures are the ones outlier rejection may drop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ConstraintKind {
    /// A node inserted into a sub-map (local SLAM's estimate, trusted).
    IntraSubmap,
    /// Consecutive nodes (local SLAM's relative motion, trusted).
    Consecutive,
    /// A node's scan matched against a finished sub-map it was not inserted into.
    LoopClosure,
}

/// One relative-pose constraint: `from_from_to` is the pose of `to` in `from`'s frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constraint {
    pub from: VertexId,
    pub to: VertexId,
    pub from_from_to: Pose2,
    /// Inverse covariance of the residual `[x, y, θ]` (symmetric positive definite).
    pub information: Mat3,
    pub kernel: RobustKernel,
    pub kind: ConstraintKind,
    /// `false` once outlier rejection has dropped it.
    pub active: bool,
}

/// Diagonal information matrix from per-axis weights (1/σ²).
#[must_use]
pub fn diagonal_information(translation_weight: f64, rotation_weight: f64) -> Mat3 {
    [
        [translation_weight, 0.0, 0.0],
        [0.0, translation_weight, 0.0],
        [0.0, 0.0, rotation_weight],
    ]
}

/// Errors of graph construction and optimisation.
#[derive(Debug, thiserror::Error)]
pub enum PoseGraphError {
    #[error("constraint refers to vertex {0} but the graph has {1} vertices")]
    UnknownVertex(u32, usize),
    #[error("constraint joins vertex {0} to itself")]
    SelfLoop(u32),
    #[error("information matrix is not finite, symmetric and positive semi-definite: {0:?}")]
    BadInformation(Mat3),
    #[error("measurement is not finite: {0:?}")]
    BadMeasurement(Pose2),
    #[error("sparse linear algebra failed: {0}")]
    LinearAlgebra(String),
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Vertex {
    pose: Pose2,
    fixed: bool,
}

/// The pose graph.
#[derive(Debug, Clone, Default)]
pub struct PoseGraph {
    vertices: Vec<Vertex>,
    constraints: Vec<Constraint>,
}

impl PoseGraph {
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a vertex with an initial estimate `world_from_vertex`.
    pub fn add_vertex(&mut self, world_from_vertex: Pose2, fixed: bool) -> VertexId {
        let id = VertexId(u32::try_from(self.vertices.len()).unwrap_or(u32::MAX));
        self.vertices.push(Vertex {
            pose: world_from_vertex,
            fixed,
        });
        id
    }

    #[must_use]
    pub fn num_vertices(&self) -> usize {
        self.vertices.len()
    }

    /// The current estimate of a vertex (`None` for an unknown id).
    #[must_use]
    pub fn pose(&self, id: VertexId) -> Option<Pose2> {
        self.vertices.get(id.0 as usize).map(|v| v.pose)
    }

    /// Overwrites a vertex's estimate (e.g. a better initial guess); ignores unknown ids.
    pub fn set_pose(&mut self, id: VertexId, world_from_vertex: Pose2) {
        if let Some(v) = self.vertices.get_mut(id.0 as usize) {
            v.pose = world_from_vertex;
        }
    }

    pub fn set_fixed(&mut self, id: VertexId, fixed: bool) {
        if let Some(v) = self.vertices.get_mut(id.0 as usize) {
            v.fixed = fixed;
        }
    }

    #[must_use]
    pub fn is_fixed(&self, id: VertexId) -> bool {
        self.vertices.get(id.0 as usize).is_some_and(|v| v.fixed)
    }

    /// Adds a constraint after validating it.
    pub fn add_constraint(
        &mut self,
        constraint: Constraint,
    ) -> Result<ConstraintId, PoseGraphError> {
        let n = self.vertices.len();
        for v in [constraint.from, constraint.to] {
            if v.0 as usize >= n {
                return Err(PoseGraphError::UnknownVertex(v.0, n));
            }
        }
        if constraint.from == constraint.to {
            return Err(PoseGraphError::SelfLoop(constraint.from.0));
        }
        let m = &constraint.from_from_to;
        if !(m.x_m.is_finite() && m.y_m.is_finite() && m.theta_rad.is_finite()) {
            return Err(PoseGraphError::BadMeasurement(*m));
        }
        if !information_is_valid(&constraint.information) {
            return Err(PoseGraphError::BadInformation(constraint.information));
        }
        let id = ConstraintId(u32::try_from(self.constraints.len()).unwrap_or(u32::MAX));
        self.constraints.push(constraint);
        Ok(id)
    }

    #[must_use]
    pub fn constraints(&self) -> &[Constraint] {
        &self.constraints
    }

    /// Re-enables or disables a constraint (ignores unknown ids).
    pub fn set_active(&mut self, id: ConstraintId, active: bool) {
        if let Some(c) = self.constraints.get_mut(id.0 as usize) {
            c.active = active;
        }
    }

    /// Squared Mahalanobis error `eᵀ Ω e` of a constraint at the current estimate.
    #[must_use]
    pub fn squared_error(&self, id: ConstraintId) -> Option<f64> {
        let c = self.constraints.get(id.0 as usize)?;
        let a = self.pose(c.from)?;
        let b = self.pose(c.to)?;
        Some(factor::squared_mahalanobis(
            &factor::residual(&a, &b, &c.from_from_to),
            &c.information,
        ))
    }

    /// Optimises all non-fixed vertices; see [`solver::optimize`].
    pub fn optimize(
        &mut self,
        options: &SolverOptions,
    ) -> Result<OptimizationReport, PoseGraphError> {
        solver::optimize(self, options)
    }
}

fn information_is_valid(m: &Mat3) -> bool {
    let finite = m.iter().flatten().all(|v| v.is_finite());
    let symmetric =
        (0..3).all(|i| (0..3).all(|j| (m[i][j] - m[j][i]).abs() <= 1e-9 * (1.0 + m[i][j].abs())));
    // Sylvester's criterion for semi-definiteness on the leading minors is not sufficient in
    // general, so check the diagonal and the 2x2 minors plus the determinant.
    let diag = (0..3).all(|i| m[i][i] >= 0.0);
    let minors = (0..3).all(|i| (0..3).all(|j| m[i][i] * m[j][j] - m[i][j] * m[j][i] >= -1e-9));
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    finite && symmetric && diag && minors && det >= -1e-9
}

#[cfg(test)]
mod tests;
