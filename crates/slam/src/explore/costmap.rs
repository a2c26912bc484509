//! The planning costmap: obstacles inflated by the robot radius with an exact Euclidean
//! distance transform (Felzenszwalb & Huttenlocher 2012, two 1-D passes), plus a traversal
//! cost that rises towards walls so paths keep clear of them when they can. Keep-out discs
//! (danger zones, [`super::keep_out`]) are lethal here too, the one place they are applied.

use super::keep_out::{KeepOutDisc, depth_field};
use super::navgrid::{CellClass, NavGrid};
use super::{ExploreError, non_negative, positive};
use crate::grid::CellIndex;
use serde::{Deserialize, Serialize};

/// How the map is turned into traversal costs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostmapOptions {
    /// Radius of the robot's footprint: cells whose centre is closer than this to an
    /// occupied cell's centre are lethal.
    pub robot_radius_m: f64,
    /// Beyond the robot radius the cost falls to zero at this distance from obstacles.
    pub inflation_radius_m: f64,
    /// Extra cost multiplier right at the robot radius: a step there costs
    /// `(1 + wall_cost_weight)` times its length; it falls quadratically to 1 at the
    /// inflation radius.
    pub wall_cost_weight: f64,
    /// Whether paths may cross unknown cells (at `1 + unknown_cost` times their length).
    /// Off by default: exploration goals are frontier cells, which are free.
    pub unknown_traversable: bool,
    pub unknown_cost: f64,
}

impl Default for CostmapOptions {
    fn default() -> Self {
        Self {
            robot_radius_m: 0.2,
            inflation_radius_m: 0.6,
            wall_cost_weight: 3.0,
            unknown_traversable: false,
            unknown_cost: 1.0,
        }
    }
}

impl CostmapOptions {
    pub fn validate(&self) -> Result<(), ExploreError> {
        non_negative("robot_radius_m", self.robot_radius_m)?;
        positive("inflation_radius_m", self.inflation_radius_m)?;
        non_negative("wall_cost_weight", self.wall_cost_weight)?;
        non_negative("unknown_cost", self.unknown_cost)?;
        if self.inflation_radius_m < self.robot_radius_m {
            return Err(ExploreError::InvalidParameter {
                name: "inflation_radius_m",
                reason: format!(
                    "must be >= robot_radius_m ({}), got {}",
                    self.robot_radius_m, self.inflation_radius_m
                ),
            });
        }
        Ok(())
    }
}

/// Traversal cost per cell for the grid search: `None` is lethal (an obstacle, inside the
/// inflated footprint, or an unknown cell when unknown is not traversable), otherwise a
/// multiplier ≥ 1 on the metric length of a step into the cell.
#[derive(Debug, Clone)]
pub struct Costmap {
    nav: NavGrid,
    /// Distance from each cell's centre to the nearest occupied cell's centre, metres
    /// (infinite when the grid has no obstacle).
    clearance_m: Vec<f32>,
    /// Step multiplier (≥ 1), or f32::INFINITY for lethal cells (keep-out discs included).
    multiplier: Vec<f32>,
    options: CostmapOptions,
    keep_out: Vec<KeepOutDisc>,
    /// With keep-out discs: how deep each cell's centre is inside them (grown by the robot
    /// radius; 0 outside) and the multiplier the cell would have without them. Empty
    /// without discs.
    keep_out_depth_m: Vec<f32>,
    base_multiplier: Vec<f32>,
}

impl Costmap {
    /// Builds the costmap of `nav` (the grid is kept: the costmap answers map questions too).
    pub fn new(nav: NavGrid, options: &CostmapOptions) -> Result<Self, ExploreError> {
        Self::with_keep_out(nav, options, &[])
    }

    /// [`Self::new`] with keep-out discs (in the grid's frame): every cell whose centre is
    /// closer than `radius_m + robot_radius_m` to a disc's centre is lethal, so no path,
    /// shortcut or frontier goal enters a disc (see [`super::keep_out`]).
    pub fn with_keep_out(
        nav: NavGrid,
        options: &CostmapOptions,
        keep_out: &[KeepOutDisc],
    ) -> Result<Self, ExploreError> {
        options.validate()?;
        for d in keep_out {
            d.validate()?;
        }
        let res = nav.resolution_m();
        let d2 = squared_distance_transform(&nav);
        let clearance_m: Vec<f32> = d2
            .iter()
            .map(|&d| {
                if d.is_finite() {
                    (d.sqrt() * res) as f32
                } else {
                    f32::INFINITY
                }
            })
            .collect();
        let span = (options.inflation_radius_m - options.robot_radius_m).max(1e-9);
        let multiplier: Vec<f32> = nav
            .cells()
            .iter()
            .zip(&clearance_m)
            .map(|(&class, &c)| {
                let c = f64::from(c);
                if class == CellClass::Occupied || c < options.robot_radius_m {
                    return f32::INFINITY;
                }
                if class == CellClass::Unknown && !options.unknown_traversable {
                    return f32::INFINITY;
                }
                let t = ((options.inflation_radius_m - c) / span).clamp(0.0, 1.0);
                let mut m = 1.0 + options.wall_cost_weight * t * t;
                if class == CellClass::Unknown {
                    m += options.unknown_cost;
                }
                m as f32
            })
            .collect();
        let (multiplier, keep_out_depth_m, base_multiplier) = if keep_out.is_empty() {
            (multiplier, Vec::new(), Vec::new())
        } else {
            let depth = depth_field(&nav, keep_out, options.robot_radius_m);
            let effective = multiplier
                .iter()
                .zip(&depth)
                .map(|(&m, &d)| if d > 0.0 { f32::INFINITY } else { m })
                .collect();
            (effective, depth, multiplier)
        };
        Ok(Self {
            nav,
            clearance_m,
            multiplier,
            options: options.clone(),
            keep_out: keep_out.to_vec(),
            keep_out_depth_m,
            base_multiplier,
        })
    }

    /// The keep-out discs this costmap applies.
    #[must_use]
    pub fn keep_out(&self) -> &[KeepOutDisc] {
        &self.keep_out
    }

    /// How deep the cell with this linear index lies inside the keep-out discs (grown by
    /// the robot radius), metres; 0 outside them.
    #[must_use]
    #[inline]
    pub fn keep_out_depth_at(&self, index: usize) -> f32 {
        self.keep_out_depth_m.get(index).copied().unwrap_or(0.0)
    }

    /// True when the cell is inside a keep-out disc (grown by the robot radius).
    #[must_use]
    pub fn in_keep_out(&self, cell: CellIndex) -> bool {
        self.nav
            .index_of(cell)
            .is_some_and(|i| self.keep_out_depth_at(i) > 0.0)
    }

    /// The step multiplier the cell would have without keep-out discs.
    #[must_use]
    #[inline]
    pub fn base_multiplier_at(&self, index: usize) -> f32 {
        self.base_multiplier
            .get(index)
            .copied()
            .unwrap_or(self.multiplier[index])
    }

    #[must_use]
    pub fn nav(&self) -> &NavGrid {
        &self.nav
    }

    #[must_use]
    pub fn options(&self) -> &CostmapOptions {
        &self.options
    }

    /// Step multiplier of a linear index; f32::INFINITY when lethal.
    #[must_use]
    #[inline]
    pub fn multiplier_at(&self, index: usize) -> f32 {
        self.multiplier[index]
    }

    /// Step multiplier of a cell; None when lethal or outside the grid.
    #[must_use]
    pub fn multiplier(&self, cell: CellIndex) -> Option<f32> {
        let m = self.multiplier[self.nav.index_of(cell)?];
        m.is_finite().then_some(m)
    }

    /// True when a robot centred in the cell is collision-free and the cell may be crossed.
    #[must_use]
    #[inline]
    pub fn traversable(&self, cell: CellIndex) -> bool {
        self.nav
            .index_of(cell)
            .is_some_and(|i| self.multiplier[i].is_finite())
    }

    /// Distance from the cell's centre to the nearest obstacle cell's centre (metres);
    /// None outside the grid, infinite when there is no obstacle.
    #[must_use]
    pub fn clearance_m(&self, cell: CellIndex) -> Option<f64> {
        Some(f64::from(self.clearance_m[self.nav.index_of(cell)?]))
    }

    /// The traversable cell nearest to `cell` (breadth-first over cells that are not
    /// obstacles, at most `max_radius_m` away): how a robot whose centre ended up inside
    /// the inflated zone (map noise, a wall seen late) finds where to plan from.
    #[must_use]
    pub fn nearest_traversable(&self, cell: CellIndex, max_radius_m: f64) -> Option<CellIndex> {
        if self.traversable(cell) {
            return Some(cell);
        }
        let start = self.nav.index_of(cell)?;
        let max_cells = (max_radius_m / self.nav.resolution_m()).ceil().max(0.0) as i64;
        let (w, h) = (self.nav.width() as i64, self.nav.height() as i64);
        let (sx, sy) = ((start as i64) % w, (start as i64) / w);
        let mut seen = vec![false; self.nav.len()];
        let mut queue = std::collections::VecDeque::from([start]);
        seen[start] = true;
        while let Some(i) = queue.pop_front() {
            if self.multiplier[i].is_finite() {
                return Some(self.nav.cell_at(i));
            }
            let (x, y) = ((i as i64) % w, (i as i64) / w);
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                if (nx - sx).abs().max((ny - sy).abs()) > max_cells {
                    continue;
                }
                let n = (ny * w + nx) as usize;
                if !seen[n] && self.nav.cells()[n] != CellClass::Occupied {
                    seen[n] = true;
                    queue.push_back(n);
                }
            }
        }
        None
    }
}

/// Squared Euclidean distance (in cells²) from every cell centre to the nearest occupied
/// cell centre; infinite everywhere when nothing is occupied.
fn squared_distance_transform(nav: &NavGrid) -> Vec<f64> {
    let (w, h) = (nav.width(), nav.height());
    let mut d: Vec<f64> = nav
        .cells()
        .iter()
        .map(|&c| {
            if c == CellClass::Occupied {
                0.0
            } else {
                f64::INFINITY
            }
        })
        .collect();
    let n = w.max(h);
    let mut f = vec![0.0; n];
    let mut out = vec![0.0; n];
    let mut v = vec![0usize; n];
    let mut z = vec![0.0; n + 1];
    // Columns, then rows.
    for x in 0..w {
        for y in 0..h {
            f[y] = d[y * w + x];
        }
        edt_1d(&f[..h], &mut out[..h], &mut v, &mut z);
        for y in 0..h {
            d[y * w + x] = out[y];
        }
    }
    for y in 0..h {
        f[..w].copy_from_slice(&d[y * w..(y + 1) * w]);
        edt_1d(&f[..w], &mut out[..w], &mut v, &mut z);
        d[y * w..(y + 1) * w].copy_from_slice(&out[..w]);
    }
    d
}

/// One-dimensional squared distance transform of a sampled function (lower envelope of
/// parabolas). Infinite samples (no obstacle) are skipped; all infinite gives all infinite.
fn edt_1d(f: &[f64], out: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let mut k: usize = 0;
    let mut any = false;
    for (q, &fq) in f.iter().enumerate() {
        if !fq.is_finite() {
            continue;
        }
        if !any {
            any = true;
            v[0] = q;
            z[0] = f64::NEG_INFINITY;
            z[1] = f64::INFINITY;
            continue;
        }
        loop {
            let p = v[k];
            let s = ((fq + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
            // z[0] is -∞, so k never goes below 0.
            if k > 0 && s <= z[k] {
                k -= 1;
                continue;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    if !any {
        out.fill(f64::INFINITY);
        return;
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let dq = q as f64 - p as f64;
        *o = dq * dq + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn grid_from(rows: &[&str]) -> NavGrid {
        let h = rows.len();
        let w = rows[0].len();
        let mut nav = NavGrid::new(0.1, CellIndex::new(0, 0), w, h).unwrap();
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
        nav
    }

    proptest! {
        #[test]
        fn distance_transform_is_exact(
            w in 1usize..12, h in 1usize..12, seed in any::<u64>(), density in 0.0..0.4f64
        ) {
            let mut nav = NavGrid::new(1.0, CellIndex::new(0, 0), w, h).unwrap();
            let mut s = seed;
            for i in 0..w * h {
                // splitmix64, enough for a test pattern.
                s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = s;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^= z >> 31;
                let occupied = (z as f64 / u64::MAX as f64) < density;
                let c = nav.cell_at(i);
                nav.set(c, if occupied { CellClass::Occupied } else { CellClass::Free });
            }
            let d = squared_distance_transform(&nav);
            for (i, &di) in d.iter().enumerate() {
                let a = nav.cell_at(i);
                let mut best = f64::INFINITY;
                for j in 0..w * h {
                    if nav.cells()[j] == CellClass::Occupied {
                        let b = nav.cell_at(j);
                        let dx = f64::from(a.x - b.x);
                        let dy = f64::from(a.y - b.y);
                        best = best.min(dx * dx + dy * dy);
                    }
                }
                prop_assert_eq!(di, best, "cell {:?}", a);
            }
        }
    }

    #[test]
    fn inflation_marks_footprint_lethal_and_costs_fall_off() {
        let nav = grid_from(&[
            "..........",
            "..........",
            ".....#....",
            "..........",
            "..........",
            "?.........",
        ]);
        let opts = CostmapOptions {
            robot_radius_m: 0.15,
            inflation_radius_m: 0.35,
            ..CostmapOptions::default()
        };
        let cm = Costmap::new(nav, &opts).unwrap();
        assert!(!cm.traversable(CellIndex::new(5, 2)), "the obstacle");
        assert!(!cm.traversable(CellIndex::new(6, 2)), "0.1 m < radius");
        assert!(!cm.traversable(CellIndex::new(6, 3)), "0.141 m < radius");
        assert!(cm.traversable(CellIndex::new(7, 2)), "0.2 m > radius");
        assert!(!cm.traversable(CellIndex::new(0, 5)), "unknown");
        assert!(!cm.traversable(CellIndex::new(-1, 0)), "outside");
        let near = cm.multiplier(CellIndex::new(7, 2)).unwrap();
        let far = cm.multiplier(CellIndex::new(9, 5)).unwrap();
        assert!(near > 1.5, "near {near}");
        assert_eq!(far, 1.0);
        assert_eq!(
            cm.nearest_traversable(CellIndex::new(6, 2), 0.5),
            Some(CellIndex::new(7, 2))
        );
        assert_eq!(cm.nearest_traversable(CellIndex::new(6, 2), 0.0), None);
    }

    #[test]
    fn unknown_can_be_made_traversable() {
        let nav = grid_from(&["...?...", "...?..."]);
        let opts = CostmapOptions {
            unknown_traversable: true,
            unknown_cost: 2.0,
            ..CostmapOptions::default()
        };
        let cm = Costmap::new(nav, &opts).unwrap();
        assert_eq!(cm.multiplier(CellIndex::new(3, 0)), Some(3.0));
        assert_eq!(cm.clearance_m(CellIndex::new(3, 0)), Some(f64::INFINITY));
    }

    #[test]
    fn rejects_inflation_inside_footprint() {
        let nav = grid_from(&["..."]);
        let opts = CostmapOptions {
            robot_radius_m: 0.5,
            inflation_radius_m: 0.3,
            ..CostmapOptions::default()
        };
        let err = Costmap::new(nav, &opts).unwrap_err();
        assert!(err.to_string().contains("inflation_radius_m"), "{err}");
    }
}
