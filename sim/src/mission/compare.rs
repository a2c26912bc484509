//! The origin paper's comparison: the same mission (same seed, site, robots) with the
//! mesh disabled, so every robot maps alone, side by side with the mission as run.

use serde::Serialize;

use super::report::MissionReport;

/// One robot's figures in one run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RobotFigures {
    pub name: String,
    pub driven_m: f64,
    pub coverage: f64,
    /// Local-frame ATE (start-aligned RMSE) and global-frame ATE (best-fit RMSE).
    pub ate_local_m: Option<f64>,
    pub ate_global_m: Option<f64>,
    /// Objects this robot located on board (before any de-duplication).
    pub objects_located: u64,
    pub messages_in: u64,
}

/// What one run achieved.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MissionFigures {
    pub coverage: f64,
    pub seen_m2: f64,
    pub kq_m2_per_m: Option<f64>,
    /// Objects that reached the console, matched to a true object after de-duplication.
    pub objects_found: usize,
    pub objects_truth: usize,
    pub objects_recall: f64,
    /// Messages delivered between nodes over the mesh, all classes.
    pub delivered_messages: u64,
    pub per_robot: Vec<RobotFigures>,
}

/// The mission with the mesh and without it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct NoMeshComparison {
    pub mesh: MissionFigures,
    pub no_mesh: MissionFigures,
}

/// The comparison figures of one report.
pub fn figures(r: &MissionReport) -> MissionFigures {
    MissionFigures {
        coverage: r.coverage,
        seen_m2: r.seen_m2,
        kq_m2_per_m: r.kq_m2_per_m,
        objects_found: r
            .objects
            .tracks
            .iter()
            .filter(|t| t.truth_id.is_some())
            .count(),
        objects_truth: r.objects.truth,
        objects_recall: r.objects.recall,
        delivered_messages: r.traffic.values().map(|s| s.delivered).sum(),
        per_robot: r
            .per_robot
            .iter()
            .map(|p| RobotFigures {
                name: p.name.clone(),
                driven_m: p.driven_m,
                coverage: p.coverage,
                ate_local_m: p.ate_local.map(|a| a.start_aligned.rmse_m),
                ate_global_m: p.ate_global.map(|a| a.best_fit.rmse_m),
                objects_located: p.objects_located,
                messages_in: p.messages_in,
            })
            .collect(),
    }
}

/// `with_mesh` and `without` side by side.
pub fn side_by_side(with_mesh: &MissionReport, without: &MissionReport) -> NoMeshComparison {
    NoMeshComparison {
        mesh: figures(with_mesh),
        no_mesh: figures(without),
    }
}
