//! Path shortcutting: a grid path becomes a few waypoints joined by straight segments. A
//! shortcut from waypoint i to a later cell j is taken only when the straight segment
//! crosses traversable cells alone, none of them costs more than the worst cell of the
//! grid path it replaces, and the segment costs no more in the costmap's metric (length
//! weighted by the cell multipliers, as A* prices a path) than that grid path. The first
//! rule keeps shortcuts off lethal and keep-out cells; the second keeps A*'s trade between
//! length and clearance: a straight line that runs closer to a wall for longer than the
//! grid path did (grazing a door jamb or a room's corner on its way) costs more and is not
//! taken, while one that only drops the grid path's zig-zag is cheaper and is.

use super::costmap::Costmap;
use crate::grid::{CellIndex, for_each_ray_cell};

/// How far ahead (in path cells) a shortcut may reach; bounds the work to
/// O(path length × window × segment length).
pub const DEFAULT_SHORTCUT_WINDOW: usize = 120;

/// Relative slack when comparing a shortcut's cost with the grid path's (rounding).
const COST_SLACK: f64 = 1e-6;

/// Shortcuts a chain of cells (as from [`astar`](super::search::astar)) into waypoints in
/// metres (grid frame): the first and last cell centres are always kept.
#[must_use]
pub fn shortcut_path(costmap: &Costmap, cells: &[CellIndex], window: usize) -> Vec<(f64, f64)> {
    let nav = costmap.nav();
    let Some(&first) = cells.first() else {
        return Vec::new();
    };
    let window = window.max(2);
    let mult = |c: CellIndex| costmap.multiplier(c).unwrap_or(f32::INFINITY);
    // prefix[k]: cost of the grid path from cells[0] to cells[k], priced as A* does (step
    // length × mean multiplier of its two cells).
    let res = nav.resolution_m();
    let mut prefix = Vec::with_capacity(cells.len());
    prefix.push(0.0_f64);
    for w in cells.windows(2) {
        let (dx, dy) = ((w[1].x - w[0].x).abs(), (w[1].y - w[0].y).abs());
        let len = res * f64::from(dx).hypot(f64::from(dy));
        let m = 0.5 * (f64::from(mult(w[0])) + f64::from(mult(w[1])));
        let last = prefix.last().copied().unwrap_or(0.0);
        prefix.push(last + len * m);
    }
    let mut out = vec![nav.cell_center_m(first)];
    let mut i = 0;
    while i + 1 < cells.len() {
        let mut best = i + 1;
        let mut worst = mult(cells[i]).max(mult(cells[i + 1]));
        let end = cells.len().min(i + 1 + window);
        for j in i + 2..end {
            worst = worst.max(mult(cells[j]));
            if segment_clear(costmap, cells[i], cells[j], worst)
                && segment_cost(costmap, cells[i], cells[j])
                    <= (prefix[j] - prefix[i]) * (1.0 + COST_SLACK)
            {
                best = j;
            }
        }
        out.push(nav.cell_center_m(cells[best]));
        i = best;
    }
    out
}

/// Cost of driving the straight segment between two cell centres in the costmap's metric:
/// its length in each cell it crosses (sampled at a quarter cell) times that cell's
/// multiplier; infinite through a lethal cell.
#[must_use]
pub fn segment_cost(costmap: &Costmap, a: CellIndex, b: CellIndex) -> f64 {
    let nav = costmap.nav();
    let (ax, ay) = nav.cell_center_m(a);
    let (bx, by) = nav.cell_center_m(b);
    let len = (bx - ax).hypot(by - ay);
    if len == 0.0 {
        return 0.0;
    }
    let n = (4.0 * len / nav.resolution_m()).ceil().max(1.0);
    let step = len / n;
    let mut cost = 0.0;
    for k in 0..n as usize {
        let t = (k as f64 + 0.5) / n;
        let c = nav.cell_of(ax + t * (bx - ax), ay + t * (by - ay));
        match costmap.multiplier(c) {
            Some(m) => cost += step * f64::from(m),
            None => return f64::INFINITY,
        }
    }
    cost
}

/// True when every cell the segment between the two cell centres crosses is traversable
/// with a multiplier of at most `max_multiplier`.
#[must_use]
pub fn segment_clear(costmap: &Costmap, a: CellIndex, b: CellIndex, max_multiplier: f32) -> bool {
    let mut clear = true;
    for_each_ray_cell(
        f64::from(a.x) + 0.5,
        f64::from(a.y) + 0.5,
        f64::from(b.x) + 0.5,
        f64::from(b.y) + 0.5,
        true,
        |x, y| {
            if clear {
                clear = costmap
                    .multiplier(CellIndex::new(x, y))
                    .is_some_and(|m| m <= max_multiplier);
            }
        },
    );
    clear
}

/// Length of a polyline in metres.
#[must_use]
pub fn polyline_length_m(points: &[(f64, f64)]) -> f64 {
    points
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::costmap::CostmapOptions;
    use crate::explore::navgrid::{CellClass, NavGrid};
    use crate::explore::search::astar;

    fn costmap(rows: &[&str]) -> Costmap {
        let h = rows.len();
        let w = rows[0].len();
        let mut nav = NavGrid::new(1.0, CellIndex::new(0, 0), w, h).unwrap();
        for (y, row) in rows.iter().enumerate() {
            for (x, c) in row.chars().enumerate() {
                let class = if c == '#' {
                    CellClass::Occupied
                } else {
                    CellClass::Free
                };
                nav.set(CellIndex::new(x as i32, y as i32), class);
            }
        }
        let opts = CostmapOptions {
            robot_radius_m: 0.0,
            inflation_radius_m: 0.01,
            ..CostmapOptions::default()
        };
        Costmap::new(nav, &opts).unwrap()
    }

    #[test]
    fn straight_corridor_becomes_one_segment() {
        let cm = costmap(&["...............", "..............."]);
        let p = astar(&cm, CellIndex::new(0, 0), CellIndex::new(14, 1), 1000).unwrap();
        let w = shortcut_path(&cm, &p.cells, DEFAULT_SHORTCUT_WINDOW);
        assert_eq!(w, vec![(0.5, 0.5), (14.5, 1.5)]);
    }

    #[test]
    fn shortcuts_stay_clear_of_obstacles_and_are_no_longer() {
        let cm = costmap(&[
            "..........",
            "....#.....",
            "....#.....",
            "....#.....",
            "..........",
        ]);
        let p = astar(&cm, CellIndex::new(0, 2), CellIndex::new(9, 2), 1000).unwrap();
        let w = shortcut_path(&cm, &p.cells, DEFAULT_SHORTCUT_WINDOW);
        assert!(w.len() >= 3, "must bend around the wall: {w:?}");
        assert!(w.len() < p.cells.len());
        assert!(polyline_length_m(&w) <= p.length_m + 1e-9);
        for s in w.windows(2) {
            let a = cm.nav().cell_of(s[0].0, s[0].1);
            let b = cm.nav().cell_of(s[1].0, s[1].1);
            assert!(
                segment_clear(&cm, a, b, f32::MAX),
                "{a:?} -> {b:?} crosses the wall"
            );
        }
    }

    /// Metres of `points` (a polyline) whose cell lies closer than `below_m` to a wall.
    fn near_wall_m(cm: &Costmap, points: &[(f64, f64)], below_m: f64) -> f64 {
        let mut near = 0.0;
        for w in points.windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = (b.0 - a.0).hypot(b.1 - a.1);
            let n = (len / 0.01).ceil().max(1.0);
            for k in 0..n as usize {
                let t = (k as f64 + 0.5) / n;
                let c = cm
                    .nav()
                    .cell_of(a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                if cm.clearance_m(c).unwrap() < below_m {
                    near += len / n;
                }
            }
        }
        near
    }

    /// A 0.9 m doorway in a wall between two rooms at the agent's resolution and costmap
    /// (0.1 m cells, lethal at 0.3 m, clearance cost to 0.9 m), from low in one room to high
    /// in the other. The grid path goes through the middle of the door and close to the wall
    /// only there; a shortcut that only checked cells against the grid path's worst one (the
    /// door's middle) could run along the wall and past the jamb at that clearance. Priced
    /// like A*, the shortcuts run no longer near the wall than the grid path does.
    #[test]
    fn shortcuts_through_a_doorway_do_not_run_along_the_wall() {
        let (w, h) = (80, 60);
        let mut nav = NavGrid::new(0.1, CellIndex::new(0, 0), w, h).unwrap();
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let wall = x == 0 || y == 0 || x == w as i32 - 1 || y == h as i32 - 1;
                // Partition at x = 4.0-4.2 m with a 0.9 m door at y = 2.0-2.9 m.
                let partition = (40..42).contains(&x) && !(20..29).contains(&y);
                let class = if wall || partition {
                    CellClass::Occupied
                } else {
                    CellClass::Free
                };
                nav.set(CellIndex::new(x, y), class);
            }
        }
        let opts = CostmapOptions {
            robot_radius_m: 0.3,
            inflation_radius_m: 0.9,
            wall_cost_weight: 6.0,
            ..CostmapOptions::default()
        };
        let cm = Costmap::new(nav, &opts).unwrap();
        for (start, goal) in [
            (CellIndex::new(10, 8), CellIndex::new(70, 50)),
            (CellIndex::new(30, 50), CellIndex::new(70, 8)),
            (CellIndex::new(36, 8), CellIndex::new(46, 52)),
        ] {
            let p = astar(&cm, start, goal, 100_000).unwrap();
            let grid: Vec<(f64, f64)> =
                p.cells.iter().map(|&c| cm.nav().cell_center_m(c)).collect();
            let smooth = shortcut_path(&cm, &p.cells, DEFAULT_SHORTCUT_WINDOW);
            assert!(smooth.len() < p.cells.len() / 4, "{smooth:?}");
            for below_m in [0.45, 0.6] {
                let (g, s) = (
                    near_wall_m(&cm, &grid, below_m),
                    near_wall_m(&cm, &smooth, below_m),
                );
                assert!(
                    s <= g + 0.1,
                    "{start:?} -> {goal:?}: {s:.2} m of the shortcut path within {below_m} m of \
                     a wall, {g:.2} m of the grid path: {smooth:?}"
                );
            }
        }
    }

    #[test]
    fn empty_and_single_cell_paths() {
        let cm = costmap(&["..."]);
        assert!(shortcut_path(&cm, &[], 10).is_empty());
        assert_eq!(
            shortcut_path(&cm, &[CellIndex::new(1, 0)], 10),
            vec![(1.5, 0.5)]
        );
    }
}
