//! Coverage % and the origin paper's coverage index KQ, from what the console holds: the
//! global map's tiles (known free area) and the robots' poses (distance driven).
//!
//! - free area `A`: cells of the global map drawn free (map_server's `free_thresh`);
//! - coverage % = `A` / `ui.site_area_m2` (the site's free floor area, which only the
//!   operator knows: without it the UI shows the area, not a percentage);
//! - KQ = `A` / Σ lᵢ (Eq. 31, [`meshslam_slam::explore::metrics::coverage_index_kq`]),
//!   m² mapped per metre driven, lᵢ the distance robot i drove
//!   ([`crate::state::RobotView::driven_m`]).

use serde::Serialize;

use crate::map::GlobalMap;

/// What the live view shows. Values are rounded (area to 0.01 m², distance to 0.1 m,
/// KQ to 0.001, % to 0.1) so an unchanged picture compares equal and is not re-sent.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CoverageView {
    /// Known free area of the global map, m².
    pub free_area_m2: f64,
    /// Known area (free, occupied or in between), m².
    pub known_area_m2: f64,
    /// `free_area_m2` over the configured site area, %, capped at 100 (`None`: no site
    /// area configured).
    pub coverage_pct: Option<f64>,
    /// Distance driven by all robots, m.
    pub driven_m: f64,
    /// KQ, m² per m (`None` until a robot has driven).
    pub kq_m2_per_m: Option<f64>,
}

fn round(v: f64, step: f64) -> f64 {
    (v / step).round() * step
}

/// Coverage of `map` and KQ over the robots' `driven_m`; `site_area_m2` <= 0: unknown.
pub fn compute(map: &GlobalMap, driven_m: &[f64], site_area_m2: f64) -> CoverageView {
    let area = map.known_area();
    from_areas(area.free_m2, area.known_m2, driven_m, site_area_m2)
}

/// [`compute`] from the areas.
pub fn from_areas(
    free_area_m2: f64,
    known_area_m2: f64,
    driven_m: &[f64],
    site_area_m2: f64,
) -> CoverageView {
    let driven: f64 = driven_m.iter().sum();
    CoverageView {
        free_area_m2: round(free_area_m2, 0.01),
        known_area_m2: round(known_area_m2, 0.01),
        coverage_pct: (site_area_m2.is_finite() && site_area_m2 > 0.0)
            .then(|| round((100.0 * free_area_m2 / site_area_m2).min(100.0), 0.1)),
        driven_m: round(driven, 0.1),
        kq_m2_per_m: meshslam_slam::explore::metrics::coverage_index_kq(free_area_m2, driven_m)
            .map(|kq| round(kq, 0.001)),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::map::{CELL_UNKNOWN, MapHeader};

    fn header(resolution_m: f64, tiles: Vec<[i32; 2]>) -> MapHeader {
        MapHeader {
            version: 1,
            digest_hex: "00".repeat(32),
            resolution_m,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            tile_side: 4,
            submap_count: 1,
            constraint_count: 0,
            tiles,
        }
    }

    #[test]
    fn free_area_counts_free_cells_and_kq_divides_by_the_distance_driven() {
        let mut map = GlobalMap::new(4);
        map.set_header(header(0.5, vec![[0, 0], [1, 0]]), 1);
        // Tile (0, 0): 6 free (0 % and 10 %), 2 occupied, 1 in between, the rest unknown.
        let mut cells = vec![CELL_UNKNOWN; 16];
        cells[..6].copy_from_slice(&[0, 0, 0, 10, 10, 10]);
        cells[6..9].copy_from_slice(&[100, 90, 50]);
        map.set_tile(0, 0, 0.5, cells, 2).unwrap();
        // Tile (1, 0): 2 free.
        let mut cells = vec![CELL_UNKNOWN; 16];
        cells[15] = 0;
        cells[0] = 5;
        map.set_tile(1, 0, 0.5, cells, 3).unwrap();
        // A tile of another resolution does not count.
        map.set_tile(2, 0, 0.1, vec![0; 16], 4).unwrap();
        let v = compute(&map, &[3.0, 1.0], 8.0);
        assert_eq!(v.free_area_m2, 2.0, "8 free cells of 0.25 m²");
        assert_eq!(v.known_area_m2, 2.75, "11 known cells");
        assert_eq!(v.coverage_pct, Some(25.0));
        assert_eq!(v.driven_m, 4.0);
        assert_eq!(v.kq_m2_per_m, Some(0.5));
    }

    #[test]
    fn without_a_site_area_or_driving_there_is_no_percentage_or_kq() {
        let v = from_areas(12.0, 15.0, &[], 0.0);
        assert_eq!(v.coverage_pct, None);
        assert_eq!(v.kq_m2_per_m, None);
        assert_eq!(v.driven_m, 0.0);
        // Coverage is capped at 100 % (a site area smaller than what was mapped).
        assert_eq!(
            from_areas(12.0, 15.0, &[2.0], 10.0).coverage_pct,
            Some(100.0)
        );
        assert_eq!(compute(&GlobalMap::new(4), &[1.0], 10.0).free_area_m2, 0.0);
    }
}
