//! Frontiers (Yamauchi 1997): free cells with an unknown 4-neighbour, grouped into
//! 8-connected clusters. Each cluster gets a centroid, a representative cell (the goal a
//! robot drives to: the cluster cell nearest the centroid that the robot can stand on), and
//! an expected information gain: the unknown area a sensor of the configured range would
//! see from the representative, found by casting rays that stop at obstacles.

use super::costmap::Costmap;
use super::navgrid::{CellClass, NavGrid};
use super::{ExploreError, positive};
use crate::grid::{CellIndex, for_each_ray_cell};
use serde::{Deserialize, Serialize};

/// Frontier detection parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrontierOptions {
    /// Clusters with fewer cells are ignored (noise, gaps between laser beams).
    pub min_cluster_cells: usize,
    /// Range of the sensor used to estimate the information gain.
    pub sensor_range_m: f64,
    /// Rays cast for the gain; 0 = enough to leave no gap at the range (⌈2π·range/res⌉).
    pub gain_rays: usize,
}

impl Default for FrontierOptions {
    fn default() -> Self {
        Self {
            min_cluster_cells: 6,
            sensor_range_m: 4.0,
            gain_rays: 0,
        }
    }
}

impl FrontierOptions {
    pub fn validate(&self) -> Result<(), ExploreError> {
        positive("sensor_range_m", self.sensor_range_m)?;
        if self.min_cluster_cells == 0 {
            return Err(ExploreError::InvalidParameter {
                name: "min_cluster_cells",
                reason: "must be >= 1".into(),
            });
        }
        Ok(())
    }
}

/// One frontier cluster.
#[derive(Debug, Clone, PartialEq)]
pub struct Frontier {
    /// The cluster's cells, in scan order (row-major).
    pub cells: Vec<CellIndex>,
    /// Mean of the cell centres (metres, grid frame).
    pub centroid_m: (f64, f64),
    /// Goal cell: a traversable cell of the cluster nearest the centroid (or, when none of
    /// the cluster is traversable, the traversable cell nearest the centroid within a
    /// robot diameter).
    pub representative: CellIndex,
    /// Unknown area visible from the representative within the sensor range (m²).
    pub gain_m2: f64,
}

impl Frontier {
    /// Centre of the representative cell (metres, grid frame).
    #[must_use]
    pub fn representative_m(&self, nav: &NavGrid) -> (f64, f64) {
        nav.cell_center_m(self.representative)
    }
}

/// 4-neighbour offsets.
const N4: [(i64, i64); 4] = [(1, 0), (-1, 0), (0, 1), (0, -1)];
/// 8-neighbour offsets.
const N8: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (-1, 1),
    (1, -1),
    (-1, -1),
];

/// True for a free cell with an unknown 4-neighbour (cells outside the grid are unknown).
#[must_use]
pub fn is_frontier_cell(nav: &NavGrid, cell: CellIndex) -> bool {
    nav.class(cell) == CellClass::Free
        && N4.iter().any(|&(dx, dy)| {
            nav.class(CellIndex::new(cell.x + dx as i32, cell.y + dy as i32)) == CellClass::Unknown
        })
}

/// Finds the frontier clusters of `costmap`'s grid. Representatives are chosen among
/// traversable cells; clusters with no traversable cell nearby are dropped (no robot can
/// stand there to look). Frontier cells inside the costmap's keep-out discs are left out.
pub fn detect_frontiers(
    costmap: &Costmap,
    options: &FrontierOptions,
) -> Result<Vec<Frontier>, ExploreError> {
    options.validate()?;
    let nav = costmap.nav();
    let (w, h) = (nav.width() as i64, nav.height() as i64);
    let cells = nav.cells();
    // Frontier mask, computed on the dense array (the hot loop of detection).
    let mut mask = vec![false; nav.len()];
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            // A frontier inside a keep-out disc is no goal and no part of a cluster.
            if cells[i] != CellClass::Free || costmap.keep_out_depth_at(i) > 0.0 {
                continue;
            }
            mask[i] = N4.iter().any(|&(dx, dy)| {
                let (nx, ny) = (x + dx, y + dy);
                nx < 0
                    || ny < 0
                    || nx >= w
                    || ny >= h
                    || cells[(ny * w + nx) as usize] == CellClass::Unknown
            });
        }
    }
    let mut frontiers = Vec::new();
    let mut seen = vec![false; nav.len()];
    let mut stack = Vec::new();
    let mut gain = GainCaster::new(nav, options);
    for start in 0..nav.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        // 8-connected component by depth-first flood fill; cells sorted afterwards so the
        // result does not depend on the traversal order.
        let mut component = Vec::new();
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            component.push(i);
            let (x, y) = (i as i64 % w, i as i64 / w);
            for &(dx, dy) in &N8 {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                let n = (ny * w + nx) as usize;
                if mask[n] && !seen[n] {
                    seen[n] = true;
                    stack.push(n);
                }
            }
        }
        if component.len() < options.min_cluster_cells {
            continue;
        }
        component.sort_unstable();
        let cluster: Vec<CellIndex> = component.iter().map(|&i| nav.cell_at(i)).collect();
        let n = cluster.len() as f64;
        let (sx, sy) = cluster.iter().fold((0.0, 0.0), |(sx, sy), &c| {
            let (x, y) = nav.cell_center_m(c);
            (sx + x, sy + y)
        });
        let centroid_m = (sx / n, sy / n);
        let Some(representative) = representative(costmap, &cluster, centroid_m) else {
            continue;
        };
        let gain_m2 = gain.gain_m2(representative);
        frontiers.push(Frontier {
            cells: cluster,
            centroid_m,
            representative,
            gain_m2,
        });
    }
    Ok(frontiers)
}

fn representative(
    costmap: &Costmap,
    cluster: &[CellIndex],
    centroid_m: (f64, f64),
) -> Option<CellIndex> {
    let nav = costmap.nav();
    let d2 = |c: CellIndex| {
        let (x, y) = nav.cell_center_m(c);
        (x - centroid_m.0).powi(2) + (y - centroid_m.1).powi(2)
    };
    // `cluster` is in index order, so min_by's first-minimum rule makes ties deterministic.
    let best = cluster
        .iter()
        .copied()
        .filter(|&c| costmap.traversable(c))
        .min_by(|&a, &b| d2(a).total_cmp(&d2(b)));
    best.or_else(|| {
        let diameter_m = 2.0 * costmap.options().robot_radius_m + nav.resolution_m();
        costmap.nearest_traversable(nav.cell_of(centroid_m.0, centroid_m.1), diameter_m)
    })
}

/// Ray caster for the information gain, with a reusable "counted" mask around the origin.
struct GainCaster<'a> {
    nav: &'a NavGrid,
    range_cells: f64,
    rays: usize,
    half: i64,
    marks: Vec<bool>,
}

impl<'a> GainCaster<'a> {
    fn new(nav: &'a NavGrid, options: &FrontierOptions) -> Self {
        let range_cells = options.sensor_range_m / nav.resolution_m();
        let rays = if options.gain_rays == 0 {
            ((2.0 * std::f64::consts::PI * range_cells).ceil() as usize).clamp(16, 4096)
        } else {
            options.gain_rays
        };
        let half = range_cells.ceil() as i64 + 1;
        let side = (2 * half + 1) as usize;
        Self {
            nav,
            range_cells,
            rays,
            half,
            marks: vec![false; side * side],
        }
    }

    fn gain_m2(&mut self, origin: CellIndex) -> f64 {
        self.marks.fill(false);
        let side = 2 * self.half + 1;
        let (ox, oy) = (f64::from(origin.x) + 0.5, f64::from(origin.y) + 0.5);
        let mut unknown = 0usize;
        for k in 0..self.rays {
            let a = 2.0 * std::f64::consts::PI * k as f64 / self.rays as f64;
            let (ex, ey) = (
                ox + self.range_cells * a.cos(),
                oy + self.range_cells * a.sin(),
            );
            let mut blocked = false;
            for_each_ray_cell(ox, oy, ex, ey, true, |x, y| {
                if blocked {
                    return;
                }
                let cell = CellIndex::new(x, y);
                match self.nav.class(cell) {
                    CellClass::Occupied => blocked = true,
                    CellClass::Free => {}
                    CellClass::Unknown => {
                        let lx = i64::from(x - origin.x) + self.half;
                        let ly = i64::from(y - origin.y) + self.half;
                        if (0..side).contains(&lx) && (0..side).contains(&ly) {
                            let m = &mut self.marks[(ly * side + lx) as usize];
                            if !*m {
                                *m = true;
                                unknown += 1;
                            }
                        }
                    }
                }
            });
        }
        let r = self.nav.resolution_m();
        unknown as f64 * r * r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::costmap::CostmapOptions;

    /// 0.1 m grid; `#` obstacle, `.` free, `?` unknown. Row 0 is y = 0.
    fn nav_from(rows: &[&str]) -> NavGrid {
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

    fn point_robot(nav: NavGrid) -> Costmap {
        let opts = CostmapOptions {
            robot_radius_m: 0.0,
            inflation_radius_m: 0.01,
            ..CostmapOptions::default()
        };
        Costmap::new(nav, &opts).unwrap()
    }

    #[test]
    fn finds_and_clusters_frontiers() {
        // A walled room open to unknown on the right (x = 8, rows 1..=5).
        let nav = nav_from(&[
            "#########???",
            "#.......????",
            "#.......????",
            "#.......????",
            "#.......????",
            "#.......????",
            "#########???",
        ]);
        let cm = point_robot(nav);
        let opts = FrontierOptions {
            min_cluster_cells: 3,
            sensor_range_m: 0.5,
            gain_rays: 0,
        };
        let f = detect_frontiers(&cm, &opts).unwrap();
        assert_eq!(f.len(), 1, "{f:?}");
        let expected: Vec<CellIndex> = (1..=5).map(|y| CellIndex::new(7, y)).collect();
        assert_eq!(f[0].cells, expected);
        assert!((f[0].centroid_m.0 - 0.75).abs() < 1e-9);
        assert!((f[0].centroid_m.1 - 0.35).abs() < 1e-9);
        assert_eq!(f[0].representative, CellIndex::new(7, 3));
        // From (7, 3) within 5 cells: the unknown half disc to the right (≈ 39 cells),
        // partly shadowed by the walls' ends.
        let cells = f[0].gain_m2 / 0.01;
        assert!(cells > 15.0 && cells < 45.0, "gain {cells} cells");
        // Minimum size filters the cluster out.
        let strict = FrontierOptions {
            min_cluster_cells: 6,
            ..opts
        };
        assert!(detect_frontiers(&cm, &strict).unwrap().is_empty());
    }

    #[test]
    fn walls_block_the_gain_and_closed_rooms_have_no_frontier() {
        let closed = point_robot(nav_from(&["#####", "#...#", "#...#", "#####"]));
        assert!(
            detect_frontiers(&closed, &FrontierOptions::default())
                .unwrap()
                .is_empty()
        );
        // Same opening, once with a wall right behind it (little unknown visible).
        let open = point_robot(nav_from(&[
            "#######?????",
            "#.....??????",
            "#.....??????",
            "#.....??????",
            "#######?????",
        ]));
        let walled = point_robot(nav_from(&[
            "#######?????",
            "#.....?#????",
            "#.....?#????",
            "#.....?#????",
            "#######?????",
        ]));
        let opts = FrontierOptions {
            min_cluster_cells: 3,
            sensor_range_m: 0.6,
            gain_rays: 0,
        };
        let g_open = detect_frontiers(&open, &opts).unwrap()[0].gain_m2;
        let g_walled = detect_frontiers(&walled, &opts).unwrap()[0].gain_m2;
        assert!(g_walled < 0.5 * g_open, "walled {g_walled} open {g_open}");
        assert!(
            (g_walled - 0.03).abs() < 1e-9,
            "three unknown cells before the wall"
        );
    }

    #[test]
    fn edge_of_the_grid_counts_as_unknown() {
        let cm = point_robot(nav_from(&["......", "......"]));
        let opts = FrontierOptions {
            min_cluster_cells: 1,
            ..FrontierOptions::default()
        };
        let f = detect_frontiers(&cm, &opts).unwrap();
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].cells.len(), 12);
    }
}
