//! Ray casting through the world grid (Amanatides & Woo 1987, "A fast voxel traversal
//! algorithm for ray tracing"). [`World::traverse`] is the one traversal; the laser, sonar,
//! camera line of sight and the radio model's wall count are all built on it.

use std::ops::ControlFlow;

use super::{Cell, World};

/// Where a ray stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance from the ray's origin to where it entered the blocking cell.
    pub range_m: f64,
    pub cell: (i64, i64),
    pub kind: Cell,
}

impl World {
    /// Visits, in order, every cell the ray `from + t * dir` crosses for `t` in
    /// `[0, max_range_m]` inside the grid, with the distance `t_enter_m` at which the ray
    /// enters it (0 for the starting cell). `dir` must be a unit vector. Stops early when
    /// `visit` breaks. Parts of the ray outside the grid are skipped (they are
    /// [`Cell::Unknown`], which no query stops at or counts).
    pub fn traverse(
        &self,
        from_m: [f64; 2],
        dir: [f64; 2],
        max_range_m: f64,
        mut visit: impl FnMut(i64, i64, f64) -> ControlFlow<()>,
    ) {
        let res = self.resolution_m;
        // Grid coordinates (cells) of the origin.
        let gx = (from_m[0] - self.origin_x_m) / res;
        let gy = (from_m[1] - self.origin_y_m) / res;
        let (w, h) = (self.width as f64, self.height as f64);
        // Clip the ray against the grid box (slab method), in metres along the ray.
        let mut t0 = 0.0f64;
        let mut t1 = max_range_m;
        for (g, d, size) in [(gx, dir[0], w), (gy, dir[1], h)] {
            if d == 0.0 {
                if !(0.0..size).contains(&g) {
                    return;
                }
            } else {
                let ta = (0.0 - g) * res / d;
                let tb = (size - g) * res / d;
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if !t0.is_finite() || !t1.is_finite() || t0 > t1 {
            return;
        }
        let sx = gx + dir[0] * t0 / res;
        let sy = gy + dir[1] * t0 / res;
        let mut ix = (sx.floor() as i64).clamp(0, self.width as i64 - 1);
        let mut iy = (sy.floor() as i64).clamp(0, self.height as i64 - 1);
        let step_x: i64 = if dir[0] > 0.0 { 1 } else { -1 };
        let step_y: i64 = if dir[1] > 0.0 { 1 } else { -1 };
        let boundary = |i: i64, s: f64, d: f64| -> (f64, f64) {
            if d > 0.0 {
                (((i + 1) as f64 - s) * res / d, res / d)
            } else if d < 0.0 {
                ((s - i as f64) * res / -d, res / -d)
            } else {
                (f64::INFINITY, f64::INFINITY)
            }
        };
        let (mut t_max_x, t_delta_x) = boundary(ix, sx, dir[0]);
        let (mut t_max_y, t_delta_y) = boundary(iy, sy, dir[1]);
        t_max_x += t0;
        t_max_y += t0;
        let mut t = t0;
        loop {
            if visit(ix, iy, t).is_break() {
                return;
            }
            if t_max_x < t_max_y {
                t = t_max_x;
                t_max_x += t_delta_x;
                ix += step_x;
            } else {
                t = t_max_y;
                t_max_y += t_delta_y;
                iy += step_y;
            }
            if t > t1 || ix < 0 || iy < 0 || ix >= self.width as i64 || iy >= self.height as i64 {
                return;
            }
        }
    }

    /// The first cell that [blocks rays](Cell::blocks_rays) along the ray from `from_m` at
    /// `angle_rad`, within `max_range_m`; `None` when nothing is hit.
    #[must_use]
    pub fn cast(&self, from_m: [f64; 2], angle_rad: f64, max_range_m: f64) -> Option<RayHit> {
        let (s, c) = angle_rad.sin_cos();
        let mut hit = None;
        self.traverse(from_m, [c, s], max_range_m, |ix, iy, t| {
            let kind = self.cells[iy as usize * self.width + ix as usize];
            if kind.blocks_rays() {
                hit = Some(RayHit {
                    range_m: t,
                    cell: (ix, iy),
                    kind,
                });
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        });
        hit.filter(|h| h.range_m <= max_range_m)
    }

    /// Whether nothing blocks the straight line from `a_m` to `b_m` (the cell containing
    /// `b_m` included: a point inside a wall is not visible).
    #[must_use]
    pub fn line_of_sight(&self, a_m: [f64; 2], b_m: [f64; 2]) -> bool {
        let (dx, dy) = (b_m[0] - a_m[0], b_m[1] - a_m[1]);
        let d = dx.hypot(dy);
        if d == 0.0 {
            return !self.cell_at_m(a_m[0], a_m[1]).blocks_rays();
        }
        self.cast(a_m, dy.atan2(dx), d).is_none()
    }

    /// Number of walls the segment `a_m`–`b_m` passes through: each maximal run of
    /// consecutive [`Cell::Wall`] cells along it counts once, so a wall counts once however
    /// thick it is and whatever the grid's resolution. Rubble is not a wall.
    #[must_use]
    pub fn walls_crossed(&self, a_m: [f64; 2], b_m: [f64; 2]) -> u32 {
        let (dx, dy) = (b_m[0] - a_m[0], b_m[1] - a_m[1]);
        let d = dx.hypot(dy);
        if d == 0.0 {
            return u32::from(self.cell_at_m(a_m[0], a_m[1]) == Cell::Wall);
        }
        let mut walls = 0u32;
        let mut in_wall = false;
        self.traverse(a_m, [dx / d, dy / d], d, |ix, iy, _| {
            let is_wall = self.cells[iy as usize * self.width + ix as usize] == Cell::Wall;
            if is_wall && !in_wall {
                walls += 1;
            }
            in_wall = is_wall;
            ControlFlow::Continue(())
        });
        walls
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    /// A 10 m x 10 m room at 0.1 m with one-cell walls all round.
    fn room() -> World {
        let mut w = World::new(0.1, 0.0, 0.0, 100, 100, Cell::Wall).unwrap();
        w.fill_cells(1, 1, 99, 99, Cell::Free);
        w
    }

    #[test]
    fn cast_hits_the_walls_of_a_box_at_known_ranges() {
        let w = room();
        let o = [5.0, 5.0];
        // Walls' inner faces at 0.1 and 9.9 m.
        let cases = [(0.0, 4.9), (FRAC_PI_2, 4.9), (PI, 4.9), (-FRAC_PI_2, 4.9)];
        for (a, r) in cases {
            let h = w.cast(o, a, 20.0).unwrap();
            assert!((h.range_m - r).abs() < 1e-9, "angle {a}: {}", h.range_m);
            assert_eq!(h.kind, Cell::Wall);
        }
        let h = w.cast(o, FRAC_PI_4, 20.0).unwrap();
        assert!(
            (h.range_m - 4.9 * 2f64.sqrt()).abs() < 1e-6,
            "{}",
            h.range_m
        );
        assert!(w.cast(o, 0.3, 2.0).is_none(), "out of range");
    }

    #[test]
    fn traverse_visits_contiguous_cells_and_clips_to_the_grid() {
        let w = room();
        let mut cells = Vec::new();
        w.traverse([-3.0, 0.55], [1.0, 0.0], 100.0, |ix, iy, t| {
            cells.push((ix, iy, t));
            ControlFlow::Continue(())
        });
        assert_eq!(cells.len(), 100);
        assert_eq!((cells[0].0, cells[0].1), (0, 5));
        assert!((cells[0].2 - 3.0).abs() < 1e-9);
        for pair in cells.windows(2) {
            assert_eq!(pair[1].0 - pair[0].0, 1);
        }
        let mut n = 0;
        w.traverse([-3.0, 0.55], [-1.0, 0.0], 100.0, |_, _, _| {
            n += 1;
            ControlFlow::Continue(())
        });
        assert_eq!(n, 0, "a ray leaving the grid visits nothing");
    }

    #[test]
    fn walls_crossed_counts_walls_not_cells() {
        let mut w = room();
        // Two internal walls, 3 cells thick at x = 3 m and one cell at x = 7 m.
        w.fill_cells(30, 1, 33, 99, Cell::Wall);
        w.fill_cells(70, 1, 71, 99, Cell::Wall);
        w.fill_cells(50, 40, 52, 60, Cell::Rubble);
        assert_eq!(w.walls_crossed([1.0, 5.0], [2.0, 5.0]), 0);
        assert_eq!(w.walls_crossed([1.0, 5.0], [4.0, 5.0]), 1);
        assert_eq!(
            w.walls_crossed([1.0, 5.0], [9.0, 5.0]),
            2,
            "rubble is not a wall"
        );
        assert_eq!(
            w.walls_crossed([-1.0, 5.0], [11.0, 5.0]),
            4,
            "outer walls too"
        );
        assert!(
            !w.line_of_sight([4.0, 5.0], [6.0, 5.0]),
            "rubble blocks sight"
        );
        assert!(w.line_of_sight([4.0, 2.0], [6.0, 2.0]));
    }
}
