//! Exploration metrics, pure: coverage of the reachable free area, and the origin paper's
//! coverage index KQ = A / Σ l_i (Eq. 31: area mapped over the total distance driven).

use super::navgrid::{CellClass, NavGrid};
use crate::grid::{CellIndex, OccupancyGrid};
use crate::pose::Pose2;

/// Coverage of the reachable free area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coverage {
    /// Free cells of the truth reachable from the start cells (4-connected).
    pub reachable_cells: usize,
    /// Of those, the cells the map knows (free or occupied: seen).
    pub seen_cells: usize,
    /// `seen_cells / reachable_cells` (0 when nothing is reachable).
    pub fraction: f64,
    /// Seen reachable area, m² (truth resolution).
    pub seen_area_m2: f64,
}

/// Free cells of `truth` 4-connected to any of `starts` (start cells that are not free in
/// the truth are ignored). Row-major mask over `truth`.
#[must_use]
pub fn reachable_free(truth: &NavGrid, starts: &[CellIndex]) -> Vec<bool> {
    let (w, h) = (truth.width() as i64, truth.height() as i64);
    let mut mask = vec![false; truth.len()];
    let mut stack: Vec<usize> = Vec::new();
    for &s in starts {
        if let Some(i) = truth.index_of(s)
            && truth.cells()[i] == CellClass::Free
            && !mask[i]
        {
            mask[i] = true;
            stack.push(i);
        }
    }
    while let Some(i) = stack.pop() {
        let (x, y) = (i as i64 % w, i as i64 / w);
        for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                continue;
            }
            let n = (ny * w + nx) as usize;
            if !mask[n] && truth.cells()[n] == CellClass::Free {
                mask[n] = true;
                stack.push(n);
            }
        }
    }
    mask
}

/// Coverage with an arbitrary "seen" predicate over truth cells.
#[must_use]
pub fn coverage_with(
    truth: &NavGrid,
    starts: &[CellIndex],
    mut seen: impl FnMut(CellIndex) -> bool,
) -> Coverage {
    let mask = reachable_free(truth, starts);
    let mut reachable_cells = 0;
    let mut seen_cells = 0;
    for (i, &m) in mask.iter().enumerate() {
        if m {
            reachable_cells += 1;
            if seen(truth.cell_at(i)) {
                seen_cells += 1;
            }
        }
    }
    let r = truth.resolution_m();
    Coverage {
        reachable_cells,
        seen_cells,
        fraction: if reachable_cells == 0 {
            0.0
        } else {
            seen_cells as f64 / reachable_cells as f64
        },
        seen_area_m2: seen_cells as f64 * r * r,
    }
}

/// Coverage of `map` (any resolution) against `truth`: a truth cell counts as seen when the
/// map cell under its centre is known. `map_from_truth` maps truth-frame points into the
/// map's frame (identity when both share a frame).
#[must_use]
pub fn coverage_of_map(
    truth: &NavGrid,
    starts: &[CellIndex],
    map: &OccupancyGrid,
    map_from_truth: &Pose2,
) -> Coverage {
    coverage_with(truth, starts, |c| {
        let (x, y) = truth.cell_center_m(c);
        let (mx, my) = map_from_truth.transform_point(x, y);
        map.is_known(map.cell_of(mx, my))
    })
}

/// KQ (Eq. 31): mapped area (m²) over the total distance driven by all robots (m). None
/// when nothing was driven or an input is not finite.
#[must_use]
pub fn coverage_index_kq(area_m2: f64, driven_m: &[f64]) -> Option<f64> {
    let total: f64 = driven_m.iter().sum();
    (area_m2.is_finite() && total.is_finite() && total > 0.0).then(|| area_m2 / total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_counts_only_reachable_free_cells() {
        // 6 × 3 truth: a wall column at x = 3 splits off 6 free cells on the right.
        let mut truth = NavGrid::new(0.5, CellIndex::new(0, 0), 7, 3).unwrap();
        for i in 0..truth.len() {
            let c = truth.cell_at(i);
            let class = if c.x == 3 {
                CellClass::Occupied
            } else {
                CellClass::Free
            };
            truth.set(c, class);
        }
        let starts = [CellIndex::new(0, 0)];
        let cov = coverage_with(&truth, &starts, |c| c.x == 0);
        assert_eq!(cov.reachable_cells, 9);
        assert_eq!(cov.seen_cells, 3);
        assert!((cov.fraction - 1.0 / 3.0).abs() < 1e-12);
        assert!((cov.seen_area_m2 - 0.75).abs() < 1e-12);
        let both = coverage_with(
            &truth,
            &[CellIndex::new(0, 0), CellIndex::new(6, 2)],
            |_| true,
        );
        assert_eq!(both.reachable_cells, 18);
        assert_eq!(both.fraction, 1.0);
        let none = coverage_with(&truth, &[CellIndex::new(3, 0)], |_| true);
        assert_eq!((none.reachable_cells, none.fraction), (0, 0.0));
    }

    #[test]
    fn coverage_of_a_map_in_another_frame_and_resolution() {
        let mut truth = NavGrid::new(0.1, CellIndex::new(0, 0), 10, 10).unwrap();
        for i in 0..truth.len() {
            truth.set(truth.cell_at(i), CellClass::Free);
        }
        // The map's frame is the truth shifted by (+1 m, 0); it knows truth x < 0.5 m.
        let map_from_truth = Pose2::new(1.0, 0.0, 0.0);
        let mut map = OccupancyGrid::new(0.05);
        for x in 20..30 {
            for y in 0..20 {
                map.update_log_odds(CellIndex::new(x, y), -1.0, -2.0, 2.0);
            }
        }
        let cov = coverage_of_map(&truth, &[CellIndex::new(0, 0)], &map, &map_from_truth);
        assert_eq!(cov.reachable_cells, 100);
        assert_eq!(cov.seen_cells, 50);
    }

    #[test]
    fn kq_is_area_over_distance() {
        assert_eq!(coverage_index_kq(120.0, &[10.0, 20.0, 30.0]), Some(2.0));
        assert_eq!(coverage_index_kq(120.0, &[]), None);
        assert_eq!(coverage_index_kq(f64::NAN, &[1.0]), None);
    }
}
