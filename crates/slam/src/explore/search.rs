//! Grid search on a [`Costmap`]: A* to one goal (8-connected, octile heuristic) and the
//! Dijkstra distance field from one start to every reachable cell (what the task split
//! needs: one field per robot prices every frontier at once).
//!
//! A step from cell a to neighbour b costs `length · (m(a) + m(b)) / 2`, with `length` the
//! metric distance between the centres (resolution or √2 · resolution) and `m ≥ 1` the
//! costmap multipliers, so the octile distance is an admissible and consistent heuristic
//! and A* returns a cheapest path. Diagonal steps may not cut a lethal corner. Ties are
//! broken deterministically: lower f, then lower h (deeper), then lower cell index.

use super::costmap::Costmap;
use crate::grid::CellIndex;
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use thiserror::Error;

/// Why no path was returned.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    #[error("start cell {0:?} is outside the map")]
    StartOutside(CellIndex),
    #[error("goal cell {0:?} is outside the map")]
    GoalOutside(CellIndex),
    #[error("start cell {0:?} is not traversable (obstacle, inflated zone or unknown)")]
    StartBlocked(CellIndex),
    #[error("goal cell {0:?} is not traversable (obstacle, inflated zone or unknown)")]
    GoalBlocked(CellIndex),
    #[error("no path: the goal is not connected to the start ({expanded} cells searched)")]
    Unreachable { expanded: usize },
    #[error("node budget of {budget} expansions exhausted before reaching the goal")]
    BudgetExhausted { budget: usize },
}

/// A path found by [`astar`]: cells from start to goal inclusive, and its cost (metres
/// weighted by the costmap multipliers) and plain metric length.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPath {
    pub cells: Vec<CellIndex>,
    pub cost: f64,
    pub length_m: f64,
    /// Cells expanded by the search.
    pub expanded: usize,
}

/// 8-neighbourhood: (dx, dy, length in cells).
pub(super) const NEIGHBOURS: [(i64, i64, f64); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, std::f64::consts::SQRT_2),
    (-1, 1, std::f64::consts::SQRT_2),
    (1, -1, std::f64::consts::SQRT_2),
    (-1, -1, std::f64::consts::SQRT_2),
];

/// Min-heap entry of a best-first search: lowest `f`, then lowest `h`, then lowest index
/// first (deterministic).
#[derive(Debug, Clone, Copy)]
pub(super) struct Open {
    pub(super) f: f64,
    pub(super) h: f64,
    pub(super) index: usize,
}

impl PartialEq for Open {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        // BinaryHeap is a max-heap: reverse every key.
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.h.total_cmp(&self.h))
            .then_with(|| other.index.cmp(&self.index))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Octile distance in cells.
#[inline]
fn octile(dx: i64, dy: i64) -> f64 {
    let (a, b) = (dx.abs().max(dy.abs()) as f64, dx.abs().min(dy.abs()) as f64);
    (a - b) + std::f64::consts::SQRT_2 * b
}

/// Search state over the whole grid.
struct Search<'a> {
    costmap: &'a Costmap,
    w: i64,
    h: i64,
    g: Vec<f64>,
    parent: Vec<u32>,
    closed: Vec<bool>,
    heap: BinaryHeap<Open>,
}

const NO_PARENT: u32 = u32::MAX;

impl<'a> Search<'a> {
    fn new(costmap: &'a Costmap, start: usize) -> Self {
        let n = costmap.nav().len();
        let mut s = Self {
            costmap,
            w: costmap.nav().width() as i64,
            h: costmap.nav().height() as i64,
            g: vec![f64::INFINITY; n],
            parent: vec![NO_PARENT; n],
            closed: vec![false; n],
            heap: BinaryHeap::new(),
        };
        s.g[start] = 0.0;
        s
    }

    /// Runs until `goal` is closed (A*) or the open set is empty (Dijkstra when `goal` is
    /// None). Returns the number of expansions, or Err(budget) when the budget ran out.
    fn run(&mut self, start: usize, goal: Option<usize>, budget: usize) -> Result<usize, usize> {
        let w = self.w;
        let (gx, gy) = goal.map_or((0, 0), |g| (g as i64 % w, g as i64 / w));
        let heuristic = move |i: usize| -> f64 {
            match goal {
                Some(_) => octile(i as i64 % w - gx, i as i64 / w - gy),
                None => 0.0,
            }
        };
        let res = self.costmap.nav().resolution_m();
        let h0 = heuristic(start) * res;
        self.heap.push(Open {
            f: h0,
            h: h0,
            index: start,
        });
        let mut expanded = 0usize;
        while let Some(Open { index, .. }) = self.heap.pop() {
            if self.closed[index] {
                continue;
            }
            if expanded >= budget {
                return Err(budget);
            }
            self.closed[index] = true;
            expanded += 1;
            if Some(index) == goal {
                return Ok(expanded);
            }
            let (x, y) = (index as i64 % self.w, index as i64 / self.w);
            let m_here = f64::from(self.costmap.multiplier_at(index));
            for &(dx, dy, len) in &NEIGHBOURS {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= self.w || ny >= self.h {
                    continue;
                }
                let n = (ny * self.w + nx) as usize;
                if self.closed[n] {
                    continue;
                }
                let m_next = self.costmap.multiplier_at(n);
                if !m_next.is_finite() {
                    continue;
                }
                if dx != 0 && dy != 0 {
                    // No corner cutting: both orthogonal neighbours must be traversable.
                    let a = (y * self.w + nx) as usize;
                    let b = (ny * self.w + x) as usize;
                    if !self.costmap.multiplier_at(a).is_finite()
                        || !self.costmap.multiplier_at(b).is_finite()
                    {
                        continue;
                    }
                }
                let g = self.g[index] + len * res * 0.5 * (m_here + f64::from(m_next));
                if g < self.g[n] {
                    self.g[n] = g;
                    self.parent[n] = index as u32;
                    let h = heuristic(n) * res;
                    self.heap.push(Open {
                        f: g + h,
                        h,
                        index: n,
                    });
                }
            }
        }
        Ok(expanded)
    }
}

/// Cheapest path from `start` to `goal` on the costmap, expanding at most `max_expansions`
/// cells. Errors say which end is bad, or whether the goal is unreachable or the budget
/// ran out.
pub fn astar(
    costmap: &Costmap,
    start: CellIndex,
    goal: CellIndex,
    max_expansions: usize,
) -> Result<GridPath, PlanError> {
    let nav = costmap.nav();
    let s = nav.index_of(start).ok_or(PlanError::StartOutside(start))?;
    let g = nav.index_of(goal).ok_or(PlanError::GoalOutside(goal))?;
    if !costmap.multiplier_at(s).is_finite() {
        return Err(PlanError::StartBlocked(start));
    }
    if !costmap.multiplier_at(g).is_finite() {
        return Err(PlanError::GoalBlocked(goal));
    }
    let mut search = Search::new(costmap, s);
    let expanded = search
        .run(s, Some(g), max_expansions)
        .map_err(|budget| PlanError::BudgetExhausted { budget })?;
    if !search.closed[g] {
        return Err(PlanError::Unreachable { expanded });
    }
    let mut cells = vec![nav.cell_at(g)];
    let mut i = g;
    while search.parent[i] != NO_PARENT {
        i = search.parent[i] as usize;
        cells.push(nav.cell_at(i));
    }
    cells.reverse();
    Ok(GridPath {
        length_m: polyline_length_cells(&cells) * nav.resolution_m(),
        cost: search.g[g],
        cells,
        expanded,
    })
}

/// Metric length of a cell chain in cells.
fn polyline_length_cells(cells: &[CellIndex]) -> f64 {
    cells
        .windows(2)
        .map(|w| f64::from(w[1].x - w[0].x).hypot(f64::from(w[1].y - w[0].y)))
        .sum()
}

/// Cost-to-reach from one start cell to every cell (Dijkstra on the same step costs as
/// [`astar`]). Cells not reached (blocked, disconnected or beyond the budget) read None.
#[derive(Debug, Clone)]
pub struct DistanceField {
    start: CellIndex,
    cost: Vec<f64>,
    parent: Vec<u32>,
    origin: CellIndex,
    width: usize,
    height: usize,
    /// True when the expansion budget stopped the search before the open set emptied.
    pub truncated: bool,
}

impl DistanceField {
    #[must_use]
    pub fn start(&self) -> CellIndex {
        self.start
    }

    fn index_of(&self, cell: CellIndex) -> Option<usize> {
        let x = i64::from(cell.x) - i64::from(self.origin.x);
        let y = i64::from(cell.y) - i64::from(self.origin.y);
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return None;
        }
        Some(y as usize * self.width + x as usize)
    }

    /// Cost of the cheapest path from the start to `cell`, None when not reached.
    #[must_use]
    pub fn cost(&self, cell: CellIndex) -> Option<f64> {
        let c = self.cost[self.index_of(cell)?];
        c.is_finite().then_some(c)
    }

    /// The cheapest path from the start to `cell` (start first), None when not reached.
    #[must_use]
    pub fn path_to(&self, cell: CellIndex) -> Option<Vec<CellIndex>> {
        let mut i = self.index_of(cell)?;
        if !self.cost[i].is_finite() {
            return None;
        }
        let w = self.width;
        let at = |i: usize| {
            CellIndex::new(
                self.origin.x + (i % w) as i32,
                self.origin.y + (i / w) as i32,
            )
        };
        let mut cells = vec![at(i)];
        while self.parent[i] != NO_PARENT {
            i = self.parent[i] as usize;
            cells.push(at(i));
        }
        cells.reverse();
        Some(cells)
    }
}

/// The Dijkstra field from `start`, expanding at most `max_expansions` cells.
pub fn distance_field(
    costmap: &Costmap,
    start: CellIndex,
    max_expansions: usize,
) -> Result<DistanceField, PlanError> {
    let nav = costmap.nav();
    let s = nav.index_of(start).ok_or(PlanError::StartOutside(start))?;
    if !costmap.multiplier_at(s).is_finite() {
        return Err(PlanError::StartBlocked(start));
    }
    let mut search = Search::new(costmap, s);
    let truncated = search.run(s, None, max_expansions).is_err();
    // Only closed cells carry final costs.
    let cost = search
        .g
        .iter()
        .zip(&search.closed)
        .map(|(&g, &c)| if c { g } else { f64::INFINITY })
        .collect();
    Ok(DistanceField {
        start,
        cost,
        parent: search.parent,
        origin: nav.origin(),
        width: nav.width(),
        height: nav.height(),
        truncated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::costmap::CostmapOptions;
    use crate::explore::navgrid::{CellClass, NavGrid};
    use proptest::prelude::*;

    /// Unit-resolution grid; `#` obstacle, `.` free, `?` unknown. Row 0 is y = 0.
    fn costmap(rows: &[&str], radius_m: f64) -> Costmap {
        let h = rows.len();
        let w = rows[0].len();
        let mut nav = NavGrid::new(1.0, CellIndex::new(0, 0), w, h).unwrap();
        for (y, row) in rows.iter().enumerate() {
            for (x, c) in row.chars().enumerate() {
                let class = match c {
                    '#' => CellClass::Occupied,
                    '.' => CellClass::Free,
                    _ => CellClass::Unknown,
                };
                nav.set(CellIndex::new(x as i32, y as i32), class);
            }
        }
        let opts = CostmapOptions {
            robot_radius_m: radius_m,
            inflation_radius_m: radius_m.max(1e-3),
            wall_cost_weight: 0.0,
            ..CostmapOptions::default()
        };
        Costmap::new(nav, &opts).unwrap()
    }

    #[test]
    fn open_grid_cost_is_octile() {
        let cm = costmap(&[".........."; 6], 0.0);
        let p = astar(&cm, CellIndex::new(0, 0), CellIndex::new(9, 4), 10_000).unwrap();
        let expected = 5.0 + 4.0 * std::f64::consts::SQRT_2;
        assert!((p.cost - expected).abs() < 1e-9, "{}", p.cost);
        assert!((p.length_m - expected).abs() < 1e-9);
        assert_eq!(p.cells.first(), Some(&CellIndex::new(0, 0)));
        assert_eq!(p.cells.last(), Some(&CellIndex::new(9, 4)));
        // Deterministic: the same call gives the same cells.
        let q = astar(&cm, CellIndex::new(0, 0), CellIndex::new(9, 4), 10_000).unwrap();
        assert_eq!(p.cells, q.cells);
    }

    #[test]
    fn goes_around_a_wall_and_never_cuts_corners() {
        let cm = costmap(
            &[
                "....#....",
                "....#....",
                "....#....",
                "....#....",
                ".........",
            ],
            0.0,
        );
        let p = astar(&cm, CellIndex::new(0, 0), CellIndex::new(8, 0), 10_000).unwrap();
        // (0,0) -> (3,4): 3 diagonals + 1 straight; 2 straight under the wall (the corner
        // (3,3) -> (4,4) may not be cut); (5,4) -> (8,0): 3 diagonals + 1 straight.
        let expected = 4.0 + 6.0 * std::f64::consts::SQRT_2;
        assert!((p.cost - expected).abs() < 1e-9, "{}", p.cost);
        for w in p.cells.windows(2) {
            let (dx, dy) = (w[1].x - w[0].x, w[1].y - w[0].y);
            assert!(dx.abs() <= 1 && dy.abs() <= 1);
            if dx != 0 && dy != 0 {
                assert!(cm.traversable(CellIndex::new(w[0].x + dx, w[0].y)));
                assert!(cm.traversable(CellIndex::new(w[0].x, w[0].y + dy)));
            }
        }
    }

    #[test]
    fn unreachable_blocked_and_budget_are_errors() {
        let cm = costmap(&["..#..", "..#..", "..#.."], 0.0);
        let e = astar(&cm, CellIndex::new(0, 0), CellIndex::new(4, 0), 1000).unwrap_err();
        assert!(matches!(e, PlanError::Unreachable { expanded: 6 }), "{e:?}");
        assert_eq!(
            astar(&cm, CellIndex::new(0, 0), CellIndex::new(2, 0), 1000),
            Err(PlanError::GoalBlocked(CellIndex::new(2, 0)))
        );
        assert_eq!(
            astar(&cm, CellIndex::new(9, 0), CellIndex::new(0, 0), 1000),
            Err(PlanError::StartOutside(CellIndex::new(9, 0)))
        );
        let open = costmap(&["...................."; 20], 0.0);
        assert_eq!(
            astar(&open, CellIndex::new(0, 0), CellIndex::new(19, 19), 5),
            Err(PlanError::BudgetExhausted { budget: 5 })
        );
    }

    #[test]
    fn inflation_closes_narrow_gaps() {
        // A one-cell gap in a wall: passable for a point robot, not for radius 1.
        let rows = [
            "....#....",
            "....#....",
            ".........",
            "....#....",
            "....#....",
        ];
        let point = costmap(&rows, 0.0);
        assert!(astar(&point, CellIndex::new(0, 2), CellIndex::new(8, 2), 1000).is_ok());
        let fat = costmap(&rows, 1.01);
        let e = astar(&fat, CellIndex::new(0, 0), CellIndex::new(8, 0), 1000).unwrap_err();
        assert!(matches!(e, PlanError::Unreachable { .. }), "{e:?}");
    }

    #[test]
    fn distance_field_matches_astar_and_paths_are_consistent() {
        let cm = costmap(&["..#......", "..#..#...", ".....#...", "##...#..."], 0.0);
        let start = CellIndex::new(0, 0);
        let field = distance_field(&cm, start, 1000).unwrap();
        assert!(!field.truncated);
        for y in 0..4 {
            for x in 0..9 {
                let c = CellIndex::new(x, y);
                match astar(&cm, start, c, 1000) {
                    Ok(p) => {
                        let f = field.cost(c).unwrap();
                        assert!((p.cost - f).abs() < 1e-9, "{c:?}: {} vs {f}", p.cost);
                        let path = field.path_to(c).unwrap();
                        assert_eq!(path.first(), Some(&start));
                        assert_eq!(path.last(), Some(&c));
                    }
                    Err(_) => assert_eq!(field.cost(c), None, "{c:?}"),
                }
            }
        }
        let short = distance_field(&cm, start, 3).unwrap();
        assert!(short.truncated);
        assert_eq!(short.cost(CellIndex::new(8, 3)), None);
    }

    /// Brute-force shortest path (Bellman-Ford relaxation until stable) on the same edges.
    fn brute_force(cm: &Costmap, start: CellIndex, goal: CellIndex) -> Option<f64> {
        let nav = cm.nav();
        let mut d = vec![f64::INFINITY; nav.len()];
        d[nav.index_of(start)?] = 0.0;
        loop {
            let mut changed = false;
            for i in 0..nav.len() {
                if !d[i].is_finite() {
                    continue;
                }
                let a = nav.cell_at(i);
                for &(dx, dy, len) in &NEIGHBOURS {
                    let b = CellIndex::new(a.x + dx as i32, a.y + dy as i32);
                    if !cm.traversable(b) {
                        continue;
                    }
                    if dx != 0
                        && dy != 0
                        && (!cm.traversable(CellIndex::new(b.x, a.y))
                            || !cm.traversable(CellIndex::new(a.x, b.y)))
                    {
                        continue;
                    }
                    let step = len
                        * nav.resolution_m()
                        * 0.5
                        * (f64::from(cm.multiplier(a).unwrap())
                            + f64::from(cm.multiplier(b).unwrap()));
                    let j = nav.index_of(b).unwrap();
                    if d[i] + step < d[j] - 1e-12 {
                        d[j] = d[i] + step;
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let g = d[nav.index_of(goal)?];
        g.is_finite().then_some(g)
    }

    proptest! {
        #[test]
        fn astar_is_optimal_against_brute_force(
            cells in proptest::collection::vec(0u8..10, 64),
            sx in 0i32..8, sy in 0i32..8, gx in 0i32..8, gy in 0i32..8,
        ) {
            let mut nav = NavGrid::new(0.5, CellIndex::new(0, 0), 8, 8).unwrap();
            for (i, &v) in cells.iter().enumerate() {
                let class = if v < 3 { CellClass::Occupied } else { CellClass::Free };
                nav.set(nav.cell_at(i), class);
            }
            nav.set(CellIndex::new(sx, sy), CellClass::Free);
            nav.set(CellIndex::new(gx, gy), CellClass::Free);
            let opts = CostmapOptions {
                robot_radius_m: 0.0,
                inflation_radius_m: 1.2,
                wall_cost_weight: 2.0,
                ..CostmapOptions::default()
            };
            let cm = Costmap::new(nav, &opts).unwrap();
            let (s, g) = (CellIndex::new(sx, sy), CellIndex::new(gx, gy));
            let expected = brute_force(&cm, s, g);
            match astar(&cm, s, g, 10_000) {
                Ok(p) => {
                    let e = expected.unwrap();
                    prop_assert!((p.cost - e).abs() < 1e-9, "astar {} vs brute {}", p.cost, e);
                }
                Err(PlanError::Unreachable { .. }) => prop_assert_eq!(expected, None),
                Err(e) => prop_assert!(false, "unexpected error {:?}", e),
            }
        }
    }
}
