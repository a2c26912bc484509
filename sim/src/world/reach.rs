//! Where a robot can get to: free space shrunk by the robot's radius (configuration
//! space), flood-filled from a start point. The generator uses it to guarantee that every
//! object of interest is reachable from home, and coverage metrics use its area as the
//! reachable free area.

use super::World;

/// The cells whose centre a robot of a given radius can reach from a start point.
#[derive(Debug, Clone, PartialEq)]
pub struct Reachability {
    width: usize,
    height: usize,
    resolution_m: f64,
    origin_m: [f64; 2],
    reachable: Vec<bool>,
    count: usize,
}

impl Reachability {
    /// Flood fill (4-connected) from `start_m` over cells where a disc of `radius_m` centred
    /// on the cell centre overlaps only free cells. Empty when the start itself is not such
    /// a cell.
    #[must_use]
    pub fn compute(world: &World, start_m: [f64; 2], radius_m: f64) -> Self {
        let (w, h) = (world.width(), world.height());
        let ok = clearance_mask(world, radius_m);
        let mut reachable = vec![false; w * h];
        let mut count = 0;
        let (sx, sy) = world.cell_of(start_m[0], start_m[1]);
        if let Some(start) = world.index(sx, sy).filter(|&i| ok[i]) {
            let mut stack = vec![start];
            reachable[start] = true;
            while let Some(i) = stack.pop() {
                count += 1;
                let (x, y) = (i % w, i / w);
                let mut push = |j: usize| {
                    if ok[j] && !reachable[j] {
                        reachable[j] = true;
                        stack.push(j);
                    }
                };
                if x > 0 {
                    push(i - 1);
                }
                if x + 1 < w {
                    push(i + 1);
                }
                if y > 0 {
                    push(i - w);
                }
                if y + 1 < h {
                    push(i + w);
                }
            }
        }
        Self {
            width: w,
            height: h,
            resolution_m: world.resolution_m(),
            origin_m: world.origin_m(),
            reachable,
            count,
        }
    }

    /// Whether the robot's centre can be brought to this point.
    #[must_use]
    pub fn is_reachable_m(&self, x_m: f64, y_m: f64) -> bool {
        let ix = ((x_m - self.origin_m[0]) / self.resolution_m).floor();
        let iy = ((y_m - self.origin_m[1]) / self.resolution_m).floor();
        if ix < 0.0 || iy < 0.0 || ix >= self.width as f64 || iy >= self.height as f64 {
            return false;
        }
        self.reachable[iy as usize * self.width + ix as usize]
    }

    /// Per cell, row-major (row 0 at the bottom).
    #[must_use]
    pub fn mask(&self) -> &[bool] {
        &self.reachable
    }

    /// Number of reachable cells.
    #[must_use]
    pub fn count(&self) -> usize {
        self.count
    }

    /// Reachable area in square metres.
    #[must_use]
    pub fn area_m2(&self) -> f64 {
        self.count as f64 * self.resolution_m * self.resolution_m
    }
}

/// Per cell: whether a disc of `radius_m` at the cell's centre overlaps only free cells.
/// Computed by stamping a disc kernel around every blocked cell that borders free space
/// (the same test as [`World::disc_is_free`] at cell centres, without testing every cell).
fn clearance_mask(world: &World, radius_m: f64) -> Vec<bool> {
    let (w, h) = (world.width() as i64, world.height() as i64);
    let res = world.resolution_m();
    let cells = world.cells();
    let mut ok: Vec<bool> = cells.iter().map(|c| c.is_traversable()).collect();
    let reach = (radius_m / res).ceil() as i64 + 1;
    let mut kernel = Vec::new();
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            // Distance from a cell centre to the square of the cell (dx, dy) away.
            let ex = ((dx.abs() as f64) - 0.5).max(0.0) * res;
            let ey = ((dy.abs() as f64) - 0.5).max(0.0) * res;
            if ex * ex + ey * ey < radius_m * radius_m {
                kernel.push((dx, dy));
            }
        }
    }
    let traversable = |x: i64, y: i64| -> bool {
        x >= 0 && y >= 0 && x < w && y < h && cells[(y * w + x) as usize].is_traversable()
    };
    // Blocked cells that touch free space (the grid's outside counts as blocked too, so the
    // border row of free cells is handled by the same rule).
    for y in -1..=h {
        for x in -1..=w {
            if traversable(x, y) {
                continue;
            }
            let borders_free = traversable(x - 1, y)
                || traversable(x + 1, y)
                || traversable(x, y - 1)
                || traversable(x, y + 1)
                || traversable(x - 1, y - 1)
                || traversable(x + 1, y + 1)
                || traversable(x - 1, y + 1)
                || traversable(x + 1, y - 1);
            if !borders_free {
                continue;
            }
            for &(dx, dy) in &kernel {
                let (cx, cy) = (x + dx, y + dy);
                if cx >= 0 && cy >= 0 && cx < w && cy < h {
                    ok[(cy * w + cx) as usize] = false;
                }
            }
        }
    }
    ok
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::world::Cell;

    #[test]
    fn a_gap_narrower_than_the_robot_splits_the_space() {
        // 10 m x 4 m at 0.1 m, a wall at x = 5 m with a 0.6 m gap.
        let mut w = World::new(0.1, 0.0, 0.0, 100, 40, Cell::Wall).unwrap();
        w.fill_cells(1, 1, 99, 39, Cell::Free);
        w.fill_cells(50, 1, 52, 39, Cell::Wall);
        w.fill_cells(50, 17, 52, 23, Cell::Free);
        let thin = Reachability::compute(&w, [2.0, 2.0], 0.2);
        assert!(thin.is_reachable_m(8.0, 2.0));
        let fat = Reachability::compute(&w, [2.0, 2.0], 0.35);
        assert!(!fat.is_reachable_m(8.0, 2.0));
        assert!(fat.is_reachable_m(4.0, 3.0));
        assert!(fat.count() < thin.count() / 2 + 10);
        // The mask agrees with the exact disc test at every cell centre. (A radius that is
        // not a multiple of half a cell: at 0.35 m some centres are exactly 0.35 m from a
        // wall edge and the two tests may round that tie differently.)
        let ok = clearance_mask(&w, 0.345);
        for iy in 0..40 {
            for ix in 0..100 {
                let c = w.cell_centre_m(ix, iy);
                assert_eq!(
                    ok[(iy * 100 + ix) as usize],
                    w.disc_is_free(c[0], c[1], 0.345),
                    "cell ({ix}, {iy})"
                );
            }
        }
        assert_eq!(Reachability::compute(&w, [0.05, 0.05], 0.2).count(), 0);
    }
}
