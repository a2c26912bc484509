//! Path shortcutting: a grid path becomes a few waypoints joined by straight segments. A
//! shortcut from waypoint i to a later cell j is taken only when the straight segment
//! crosses traversable cells alone and none of them costs more than the worst cell of the
//! grid path it replaces, so shortcuts never bring the robot closer to walls than A* did.

use super::costmap::Costmap;
use crate::grid::{CellIndex, for_each_ray_cell};

/// How far ahead (in path cells) a shortcut may reach; bounds the work to
/// O(path length × window × segment length).
pub const DEFAULT_SHORTCUT_WINDOW: usize = 120;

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
    let mut out = vec![nav.cell_center_m(first)];
    let mut i = 0;
    while i + 1 < cells.len() {
        let mut best = i + 1;
        let mut worst = mult(cells[i]).max(mult(cells[i + 1]));
        let end = cells.len().min(i + 1 + window);
        for j in i + 2..end {
            worst = worst.max(mult(cells[j]));
            if segment_clear(costmap, cells[i], cells[j], worst) {
                best = j;
            }
        }
        out.push(nav.cell_center_m(cells[best]));
        i = best;
    }
    out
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
