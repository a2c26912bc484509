//! Sub-maps: local occupancy grids anchored at a pose of the local frame. Local SLAM inserts
//! a fixed number of scans into each; once finished a sub-map is immutable and shared
//! (`Arc<Submap>`): it is what global SLAM matches against and what robots exchange.

use crate::grid::{InsertionModel, OccupancyGrid};
use crate::pose::Pose2;
use crate::scan::RangeScan;
use serde::{Deserialize, Serialize};

/// Index of a sub-map within one robot's trajectory (0, 1, 2, ... in creation order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct SubmapIndex(pub u32);

/// How sub-maps are cut.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SubmapOptions {
    /// Scans inserted into a sub-map before it is finished. Two sub-maps are active at a
    /// time; a new one starts when the newest has half this many, so every scan lands in two
    /// sub-maps and a finished sub-map always has an overlapping successor.
    pub num_range_data: u32,
    /// Side of the square a sub-map may grow to, in cells (bounded growth).
    pub max_extent_cells: u32,
}

impl Default for SubmapOptions {
    fn default() -> Self {
        Self {
            num_range_data: 90,
            max_extent_cells: 4096,
        }
    }
}

/// A local grid anchored at `local_from_submap`; the grid is in the sub-map frame.
#[derive(Debug, Clone)]
pub struct Submap {
    pub id: SubmapIndex,
    pub local_from_submap: Pose2,
    pub grid: OccupancyGrid,
    pub num_scans: u32,
    pub finished: bool,
}

impl Submap {
    /// An empty sub-map anchored at `local_from_submap`.
    #[must_use]
    pub fn new(
        id: SubmapIndex,
        local_from_submap: Pose2,
        resolution_m: f64,
        max_extent_cells: u32,
    ) -> Self {
        Self {
            id,
            local_from_submap,
            grid: OccupancyGrid::with_max_extent(resolution_m, max_extent_cells),
            num_scans: 0,
            finished: false,
        }
    }

    /// Inserts a scan taken at `local_from_robot` (local frame) and counts it.
    pub fn insert_scan(
        &mut self,
        local_from_robot: &Pose2,
        scan: &RangeScan,
        model: &InsertionModel,
    ) {
        let submap_from_robot = self.local_from_submap.between(local_from_robot);
        self.grid.insert_scan(&submap_from_robot, scan, model);
        self.num_scans += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn insertion_uses_the_submap_frame() {
        let mut s = Submap::new(
            SubmapIndex(3),
            Pose2::new(10.0, 0.0, std::f64::consts::FRAC_PI_2),
            0.05,
            1024,
        );
        let scan = RangeScan {
            stamp_ns: 0,
            robot_from_laser: Pose2::IDENTITY,
            hits_robot_m: vec![[1.0, 0.0]],
            misses_robot_m: vec![],
        };
        // Robot at local (10, 0) facing +y: the hit is at local (10, 1) = sub-map (1, 0).
        s.insert_scan(
            &Pose2::new(10.0, 0.0, std::f64::consts::FRAC_PI_2),
            &scan,
            &InsertionModel::default(),
        );
        assert!(s.grid.log_odds(s.grid.cell_of(1.0, 0.0)) > 0.0);
        assert_eq!(s.num_scans, 1);
    }
}
