//! Autonomous exploration, multi-robot task split, relay deployment and exploration metrics.
//!
//! Pure like the rest of the crate: no I/O, no clock, no randomness at all. A robot runs the
//! whole pipeline on its own map (and keeps doing so when cut off from the master); the
//! master runs the same pipeline on the global map for every robot it can reach, and the
//! assignment step then splits the frontiers between them.
//!
//! ```text
//! OccupancyGrid --classify--> NavGrid --detect--> frontiers (clusters, gain)
//!                                │
//!                                └--inflate--> Costmap --search--> distance fields, A* paths
//! fields + frontiers --assign (Hungarian)--> one goal per robot --shortcut--> waypoints
//! waypoints + pose --pure pursuit--> (v, ω)
//! NavGrid + link model --relay planner--> relay positions; breadcrumb policy --> drop / keep
//! ```
//!
//! Point tasks (the operator's goals for any robot, [`task`]) outrank frontiers: each goes
//! to the exploring robot it costs least, kept by its holder across cycles.
//!
//! Danger zones enter as keep-out discs of the costmap ([`keep_out`]): lethal for paths
//! and frontier goals; a robot inside one is planned out of it first.
//!
//! Frames: everything is in the frame of the grid it was computed from (the robot's local
//! map frame on a robot, the global map frame on the master); positions are metres in that
//! frame, cells are that grid's [`CellIndex`](crate::grid::CellIndex). See docs/exploration.md.

pub mod assign;
pub mod costmap;
pub mod follow;
pub mod frontier;
pub mod goal;
pub mod keep_out;
pub mod metrics;
pub mod navgrid;
pub mod relay;
pub mod search;
pub mod smooth;
pub mod task;

pub use assign::{
    Assignment, CostMatrix, TaskWeights, assign_min_cost, best_frontier, cost_matrix, split_tasks,
};
pub use costmap::{Costmap, CostmapOptions};
pub use follow::{FollowCommand, FollowStatus, PathFollower, PurePursuitOptions};
pub use frontier::{Frontier, FrontierOptions, detect_frontiers};
pub use goal::{
    Goal, GoalKind, Plan, PlanOptions, RobotMode, RobotState, plan_goals, plan_goals_with_tasks,
};
pub use keep_out::{KeepOutDisc, escape_path, path_enters};
pub use metrics::{Coverage, coverage_index_kq, coverage_of_map, coverage_with};
pub use navgrid::{CellClass, ClassifyOptions, NavGrid};
pub use relay::{
    BreadcrumbDecision, BreadcrumbOptions, BreadcrumbPolicy, KeepReason, LinkModel, RelayPlan,
    RelayPlanOptions, plan_relays,
};
pub use search::{DistanceField, GridPath, PlanError, astar, distance_field};
pub use smooth::{polyline_length_m, shortcut_path};
pub use task::{PointTask, TaskOutcome, split_point_tasks};

use thiserror::Error;

/// Invalid parameters or inputs of the exploration functions (a typed error, never a panic).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ExploreError {
    /// A parameter is out of range; names the parameter and says what it must be.
    #[error("invalid exploration parameter `{name}`: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    /// Two inputs that must describe the same grid do not.
    #[error("grid mismatch: {0}")]
    GridMismatch(String),
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<(), ExploreError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ExploreError::InvalidParameter {
            name,
            reason: format!("must be finite and > 0, got {value}"),
        })
    }
}

/// Checks that `value` is finite and ≥ 0.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<(), ExploreError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ExploreError::InvalidParameter {
            name,
            reason: format!("must be finite and >= 0, got {value}"),
        })
    }
}
