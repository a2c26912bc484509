//! Laser scans prepared for matching and insertion: points in the robot frame, split into
//! real returns (hits) and no-return beams (misses, free space only), voxel-filtered.

use crate::pose::Pose2;
use crate::sensor::LaserScanInput;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// How raw laser ranges become a [`RangeScan`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScanOptions {
    /// Returns closer than this are discarded (robot body, dust on the window).
    pub min_range_m: f32,
    /// Returns farther than this are used as free space only (clipped to `miss_range_m`):
    /// far returns are sparse and their angular error dominates.
    pub max_range_m: f32,
    /// Length of the free-space ray inserted for no-return beams and too-far returns.
    /// 0 disables free space from such beams.
    pub miss_range_m: f32,
    /// Side of the voxel filter applied to hits (one point kept per voxel, the first in
    /// beam order). 0 disables the filter.
    pub voxel_size_m: f32,
}

impl Default for ScanOptions {
    fn default() -> Self {
        Self {
            min_range_m: 0.1,
            max_range_m: 30.0,
            miss_range_m: 5.0,
            voxel_size_m: 0.025,
        }
    }
}

/// A laser scan prepared for matching and insertion.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeScan {
    pub stamp_ns: u64,
    pub robot_from_laser: Pose2,
    /// Endpoints of real returns in the robot frame (voxel-filtered).
    pub hits_robot_m: Vec<[f32; 2]>,
    /// No-return beams clipped to the miss length, robot frame (free space only).
    pub misses_robot_m: Vec<[f32; 2]>,
}

impl RangeScan {
    /// Converts a raw scan. Non-finite, non-positive and at-or-beyond-`range_max_m`
    /// readings are no-returns.
    #[must_use]
    pub fn from_input(input: &LaserScanInput, options: &ScanOptions) -> Self {
        let mut hits = Vec::with_capacity(input.ranges_m.len());
        let mut misses = Vec::new();
        let mut voxels: HashSet<(i32, i32)> = HashSet::with_capacity(input.ranges_m.len());
        let sensor_max = input.range_max_m as f32;
        for (i, &r) in input.ranges_m.iter().enumerate() {
            let angle = input.angle_min_rad + input.angle_increment_rad * i as f64;
            let (s, c) = angle.sin_cos();
            let is_return = r.is_finite() && r > 0.0 && r < sensor_max;
            if is_return && r < options.min_range_m {
                continue;
            }
            if is_return && r <= options.max_range_m {
                let (x, y) = input
                    .robot_from_laser
                    .transform_point(c * f64::from(r), s * f64::from(r));
                if options.voxel_size_m > 0.0 {
                    let inv = 1.0 / f64::from(options.voxel_size_m);
                    let key = ((x * inv).floor() as i32, (y * inv).floor() as i32);
                    if !voxels.insert(key) {
                        continue;
                    }
                }
                hits.push([x as f32, y as f32]);
            } else if options.miss_range_m > 0.0 {
                let m = f64::from(options.miss_range_m);
                let (x, y) = input.robot_from_laser.transform_point(c * m, s * m);
                misses.push([x as f32, y as f32]);
            }
        }
        Self {
            stamp_ns: input.stamp_ns,
            robot_from_laser: input.robot_from_laser,
            hits_robot_m: hits,
            misses_robot_m: misses,
        }
    }

    /// Hits further thinned by a coarser voxel filter (for matching: fewer, evenly spread
    /// points). Returns all hits when `voxel_size_m` ≤ 0.
    #[must_use]
    pub fn thinned_hits(&self, voxel_size_m: f32) -> Vec<[f32; 2]> {
        if voxel_size_m <= 0.0 {
            return self.hits_robot_m.clone();
        }
        let inv = 1.0 / voxel_size_m;
        let mut seen: HashSet<(i32, i32)> = HashSet::with_capacity(self.hits_robot_m.len());
        self.hits_robot_m
            .iter()
            .filter(|p| seen.insert(((p[0] * inv).floor() as i32, (p[1] * inv).floor() as i32)))
            .copied()
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(ranges: Vec<f32>) -> LaserScanInput {
        LaserScanInput {
            stamp_ns: 7,
            angle_min_rad: -std::f64::consts::FRAC_PI_2,
            angle_increment_rad: std::f64::consts::FRAC_PI_2,
            range_max_m: 81.0,
            ranges_m: ranges,
            robot_from_laser: Pose2::new(0.1, 0.0, 0.0),
        }
    }

    #[test]
    fn splits_hits_and_misses() {
        let s = RangeScan::from_input(&input(vec![2.0, 81.83, f32::NAN]), &ScanOptions::default());
        assert_eq!(s.hits_robot_m.len(), 1);
        assert!(
            (s.hits_robot_m[0][0] - 0.1).abs() < 1e-5 && (s.hits_robot_m[0][1] + 2.0).abs() < 1e-5
        );
        assert_eq!(s.misses_robot_m.len(), 2);
        assert!(
            (s.misses_robot_m[0][0] - 5.1).abs() < 1e-5,
            "no-return beam clipped to 5 m"
        );
    }

    #[test]
    fn too_close_dropped_and_too_far_is_free_space() {
        let s = RangeScan::from_input(&input(vec![0.05, 40.0, 3.0]), &ScanOptions::default());
        assert_eq!(s.hits_robot_m.len(), 1);
        assert_eq!(s.misses_robot_m.len(), 1);
    }

    #[test]
    fn voxel_filter_merges_close_points() {
        let mut inp = input(vec![2.0; 100]);
        inp.angle_increment_rad = 1e-4;
        let s = RangeScan::from_input(&inp, &ScanOptions::default());
        assert!(s.hits_robot_m.len() < 5, "{} points", s.hits_robot_m.len());
        assert!(s.thinned_hits(0.5).len() <= s.hits_robot_m.len());
    }
}
