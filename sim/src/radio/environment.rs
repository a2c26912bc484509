//! What the radio model asks of the world: how many walls a ray crosses.

/// The world as the radio sees it. The simulator's `World` implements it (its
/// `walls_crossed`); [`WallSegments`] and [`OpenSpace`] are small environments of their
/// own (walls given as segments; no walls at all).
pub trait RadioEnvironment {
    /// Number of walls crossed by the straight segment from `a_m` to `b_m` (world frame,
    /// metres). Each one adds `RadioConfig::wall_loss_db`.
    fn walls_crossed(&self, a_m: [f64; 2], b_m: [f64; 2]) -> u32;
}

/// No walls anywhere (open field, or a first estimate before a map exists).
#[derive(Debug, Clone, Copy, Default)]
pub struct OpenSpace;

impl RadioEnvironment for OpenSpace {
    fn walls_crossed(&self, _a_m: [f64; 2], _b_m: [f64; 2]) -> u32 {
        0
    }
}

/// Walls as line segments `[[x0, y0], [x1, y1]]` in metres; a ray crossing a segment
/// (proper intersection, or touching it) counts one wall.
#[derive(Debug, Clone, Default)]
pub struct WallSegments {
    pub walls_m: Vec<[[f64; 2]; 2]>,
}

impl WallSegments {
    pub fn new(walls_m: Vec<[[f64; 2]; 2]>) -> Self {
        Self { walls_m }
    }
}

impl RadioEnvironment for WallSegments {
    fn walls_crossed(&self, a_m: [f64; 2], b_m: [f64; 2]) -> u32 {
        let count = self
            .walls_m
            .iter()
            .filter(|w| segments_intersect(a_m, b_m, w[0], w[1]))
            .count();
        u32::try_from(count).unwrap_or(u32::MAX)
    }
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

fn on_segment(p: [f64; 2], q: [f64; 2], r: [f64; 2]) -> bool {
    r[0] >= p[0].min(q[0])
        && r[0] <= p[0].max(q[0])
        && r[1] >= p[1].min(q[1])
        && r[1] <= p[1].max(q[1])
}

/// Standard orientation test, touching counts.
fn segments_intersect(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on_segment(q1, q2, p1))
        || (d2 == 0.0 && on_segment(q1, q2, p2))
        || (d3 == 0.0 && on_segment(p1, p2, q1))
        || (d4 == 0.0 && on_segment(p1, p2, q2))
}

/// The simulated site: walls are counted along the ray by the world's one ray traversal.
impl RadioEnvironment for crate::world::World {
    fn walls_crossed(&self, a_m: [f64; 2], b_m: [f64; 2]) -> u32 {
        crate::world::World::walls_crossed(self, a_m, b_m)
    }
}

#[cfg(test)]
mod world_tests {
    #![allow(clippy::unwrap_used)]
    use super::RadioEnvironment;
    use crate::world::{Cell, World};

    #[test]
    fn the_world_counts_each_wall_once_for_the_radio() {
        // 10 m x 4 m at 0.1 m, two walls (one 3 cells thick) across the x axis.
        let mut world = World::new(0.1, 0.0, 0.0, 100, 40, Cell::Free).unwrap();
        for iy in 0..40 {
            world.set_cell(30, iy, Cell::Wall);
            for ix in 60..63 {
                world.set_cell(ix, iy, Cell::Wall);
            }
        }
        let env: &dyn RadioEnvironment = &world;
        assert_eq!(env.walls_crossed([0.5, 2.0], [2.5, 2.0]), 0);
        assert_eq!(env.walls_crossed([0.5, 2.0], [5.0, 2.0]), 1);
        assert_eq!(env.walls_crossed([0.5, 2.0], [9.5, 2.0]), 2);
    }
}
