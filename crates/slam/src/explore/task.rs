//! Point tasks that outrank frontiers: a place some robot (any one) must go to, such as
//! an operator's goal mark for no robot in particular. Each task goes to exactly one of
//! the exploring robots, the one for which it costs least (costmap-weighted path length,
//! the same distance fields that price the frontiers); the robots that took a task are
//! out of the frontier split for that cycle.
//!
//! Hysteresis: a task remembers its `holder`, the robot that took it in an earlier cycle.
//! While the holder still takes part (it is one of the rows) and can reach the task, it
//! keeps it whatever the others' costs, so a goal does not bounce between robots as they
//! move; only the tasks without a holder (or whose holder left) are split, with the
//! Kuhn-Munkres solver of [`assign_min_cost`]: as many tasks as possible taken, then the
//! least total path cost.

use super::ExploreError;
use super::assign::{CostMatrix, assign_min_cost};
use super::search::PlanError;

/// One point task as the planner gets it (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct PointTask {
    /// The point (metres, map frame).
    pub point_m: (f64, f64),
    /// The robot (index into the robots given to the planner) that took it in an earlier
    /// cycle: it keeps it while it explores and can reach it.
    pub holder: Option<usize>,
    /// Robots (indices into the robots given to the planner) that may not take it (they
    /// declined it).
    pub excluded: Vec<usize>,
}

impl PointTask {
    /// A task at `point_m` nobody holds yet.
    #[must_use]
    pub fn at(point_m: (f64, f64)) -> Self {
        Self {
            point_m,
            holder: None,
            excluded: Vec::new(),
        }
    }
}

/// What became of one task this cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskOutcome {
    /// Robot `robot` (index into the robots given to the planner) takes it; `kept`: it
    /// was the holder.
    Taken { robot: usize, kept: bool },
    /// Exploring robots may take it but none can reach it on this map: its point has no
    /// traversable cell near it (the error says why), or no path leads there.
    Unreachable(Option<PlanError>),
    /// No robot is free for it: none explores, the ones that could take it declined it,
    /// or each of them took another task.
    Waiting,
}

/// The split of point tasks among rows (robots): `costs` is rows × tasks, `None` where a
/// row cannot reach a task or may not take it; `holders[j]` is task j's holding row.
/// Returns each task's row. A holder that can reach its task keeps it (one task per row:
/// of two tasks naming the same holder, the first keeps it); the other tasks go to the
/// other rows at least total cost, as many as possible.
pub fn split_point_tasks(
    costs: &CostMatrix,
    holders: &[Option<usize>],
) -> Result<Vec<Option<usize>>, ExploreError> {
    if holders.len() != costs.columns {
        return Err(ExploreError::GridMismatch(format!(
            "{} holders for {} tasks",
            holders.len(),
            costs.columns
        )));
    }
    let mut row_of_task: Vec<Option<usize>> = vec![None; costs.columns];
    let mut row_busy = vec![false; costs.rows];
    for (j, h) in holders.iter().enumerate() {
        if let Some(i) = *h
            && i < costs.rows
            && !row_busy[i]
            && costs.at(i, j).is_some()
        {
            row_of_task[j] = Some(i);
            row_busy[i] = true;
        }
    }
    let rows: Vec<usize> = (0..costs.rows).filter(|&i| !row_busy[i]).collect();
    let tasks: Vec<usize> = (0..costs.columns)
        .filter(|&j| row_of_task[j].is_none())
        .collect();
    let mut entries = Vec::with_capacity(rows.len() * tasks.len());
    for &i in &rows {
        for &j in &tasks {
            entries.push(costs.at(i, j));
        }
    }
    let matrix = CostMatrix::new(rows.len(), tasks.len(), entries)?;
    for (k, a) in assign_min_cost(&matrix)?.into_iter().enumerate() {
        if let (Some(c), Some(_)) = (a.column, a.cost) {
            row_of_task[tasks[c]] = Some(rows[k]);
        }
    }
    Ok(row_of_task)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: usize, columns: usize, costs: &[Option<f64>]) -> CostMatrix {
        CostMatrix::new(rows, columns, costs.to_vec()).unwrap()
    }

    #[test]
    fn each_task_goes_to_the_cheapest_free_row() {
        // Rows: 3 robots; columns: 2 tasks. Task 0 is cheapest for row 2, task 1 for row 0;
        // row 1 reaches neither cheaply and stays free (for the frontiers).
        let m = matrix(
            3,
            2,
            &[
                Some(4.0),
                Some(1.0),
                Some(9.0),
                Some(8.0),
                Some(2.0),
                Some(7.0),
            ],
        );
        assert_eq!(
            split_point_tasks(&m, &[None, None]).unwrap(),
            vec![Some(2), Some(0)]
        );
        // Unreachable for everyone: nobody; a row that cannot reach it is never chosen.
        let m = matrix(2, 2, &[None, Some(5.0), None, Some(1.0)]);
        assert_eq!(
            split_point_tasks(&m, &[None, None]).unwrap(),
            vec![None, Some(1)]
        );
        // More tasks than rows: the cheaper total wins, the rest waits.
        let m = matrix(1, 2, &[Some(3.0), Some(1.0)]);
        assert_eq!(
            split_point_tasks(&m, &[None, None]).unwrap(),
            vec![None, Some(0)]
        );
        assert!(split_point_tasks(&m, &[None]).is_err());
    }

    #[test]
    fn the_holder_keeps_its_task_while_it_can_reach_it() {
        // Row 1 holds the task; row 0 is now much cheaper: row 1 keeps it (hysteresis).
        let m = matrix(2, 1, &[Some(1.0), Some(30.0)]);
        assert_eq!(split_point_tasks(&m, &[Some(1)]).unwrap(), vec![Some(1)]);
        // Without a holder the cheapest takes it.
        assert_eq!(split_point_tasks(&m, &[None]).unwrap(), vec![Some(0)]);
        // The holder left the split (not a row any more: here the holder index is out of
        // range) or cannot reach it: the others split it.
        assert_eq!(split_point_tasks(&m, &[Some(5)]).unwrap(), vec![Some(0)]);
        let m = matrix(2, 1, &[Some(1.0), None]);
        assert_eq!(split_point_tasks(&m, &[Some(1)]).unwrap(), vec![Some(0)]);
        // Two tasks name the same holder: the first keeps it, the second goes to the
        // other row although the holder is cheaper for it.
        let m = matrix(2, 2, &[Some(9.0), Some(9.0), Some(1.0), Some(1.0)]);
        assert_eq!(
            split_point_tasks(&m, &[Some(1), Some(1)]).unwrap(),
            vec![Some(1), Some(0)]
        );
        // A kept task takes its holder out of the split of the others.
        let m = matrix(2, 2, &[Some(5.0), Some(9.0), Some(1.0), Some(1.0)]);
        assert_eq!(
            split_point_tasks(&m, &[None, Some(0)]).unwrap(),
            vec![Some(1), Some(0)]
        );
    }
}
