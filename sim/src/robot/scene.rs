//! What one robot's body and sensors meet: the site's grid and the other robots' bodies,
//! each a disc of its footprint radius. The one place for robot-robot geometry: the
//! differential drive's collision test and every sensor's ray go through a [`Scene`], so
//! a robot is an obstacle to the others and a return in their laser and sonar, and never
//! to itself.

use crate::world::World;

/// A robot's body on the floor: a disc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    pub centre_m: [f64; 2],
    pub radius_m: f64,
}

impl Disc {
    /// Distance along the ray `from_m + t · dir` (`dir` a unit vector), `t ≥ 0`, at which
    /// it enters the disc: 0 when `from_m` is inside, `None` when it misses.
    #[must_use]
    pub fn ray_entry_m(&self, from_m: [f64; 2], dir: [f64; 2]) -> Option<f64> {
        let m = [from_m[0] - self.centre_m[0], from_m[1] - self.centre_m[1]];
        let b = m[0] * dir[0] + m[1] * dir[1];
        let c = m[0] * m[0] + m[1] * m[1] - self.radius_m * self.radius_m;
        if c <= 0.0 {
            return Some(0.0);
        }
        if b > 0.0 {
            return None;
        }
        let disc = b * b - c;
        (disc >= 0.0).then(|| -b - disc.sqrt())
    }

    /// Distance between the centres.
    #[must_use]
    pub fn centre_distance_m(&self, to_m: [f64; 2]) -> f64 {
        (to_m[0] - self.centre_m[0]).hypot(to_m[1] - self.centre_m[1])
    }
}

/// The world plus every robot's body this tick, seen from one robot (or from nobody).
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    pub world: &'a World,
    /// Every robot's body, in robot index order.
    bodies: &'a [Disc],
    /// Index of the observer's own body in `bodies`: it never sees or hits itself.
    own: Option<usize>,
}

/// What stopped a motion: the grid, another robot, or both.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Blocked {
    pub world: bool,
    pub robot: bool,
}

impl Blocked {
    #[must_use]
    pub fn any(self) -> bool {
        self.world || self.robot
    }
}

impl<'a> Scene<'a> {
    /// The grid alone (no other robots).
    #[must_use]
    pub fn world_only(world: &'a World) -> Self {
        Self {
            world,
            bodies: &[],
            own: None,
        }
    }

    /// The grid and `bodies`, seen by the robot whose body is `bodies[own]`.
    #[must_use]
    pub fn new(world: &'a World, bodies: &'a [Disc], own: usize) -> Self {
        Self {
            world,
            bodies,
            own: Some(own),
        }
    }

    /// The other robots' bodies.
    pub fn others(&self) -> impl Iterator<Item = &'a Disc> + 'a {
        let own = self.own;
        self.bodies
            .iter()
            .enumerate()
            .filter(move |(i, _)| Some(*i) != own)
            .map(|(_, d)| d)
    }

    /// Whether moving a disc of `radius_m` from `from_m` to `to_m` ends overlapping the
    /// grid's obstacles or another robot. Another robot blocks only a move that brings
    /// the two closer while overlapping, so two bodies that somehow overlap may still
    /// part.
    #[must_use]
    pub fn blocked(&self, from_m: [f64; 2], to_m: [f64; 2], radius_m: f64) -> Blocked {
        Blocked {
            world: !self.world.disc_is_free(to_m[0], to_m[1], radius_m),
            robot: self.others().any(|o| {
                let after = o.centre_distance_m(to_m);
                after < radius_m + o.radius_m && after < o.centre_distance_m(from_m)
            }),
        }
    }

    /// Range along the ray from `from_m` at `angle_rad` to the first thing that stops it
    /// within `max_range_m`: the nearer of the grid's first ray-blocking cell and another
    /// robot's disc (ray-circle intersection); `None` when nothing does.
    #[must_use]
    pub fn cast(&self, from_m: [f64; 2], angle_rad: f64, max_range_m: f64) -> Option<f64> {
        let (s, c) = angle_rad.sin_cos();
        let wall = self
            .world
            .cast(from_m, angle_rad, max_range_m)
            .map(|h| h.range_m);
        self.others()
            .filter_map(|o| o.ray_entry_m(from_m, [c, s]))
            .filter(|&t| t <= max_range_m)
            .chain(wall)
            .reduce(f64::min)
    }

    /// Whether nothing (grid or another robot) blocks the straight line from `a_m` to
    /// `b_m`.
    #[must_use]
    pub fn line_of_sight(&self, a_m: [f64; 2], b_m: [f64; 2]) -> bool {
        if !self.world.line_of_sight(a_m, b_m) {
            return false;
        }
        let (dx, dy) = (b_m[0] - a_m[0], b_m[1] - a_m[1]);
        let d = dx.hypot(dy);
        if d == 0.0 {
            return self.others().all(|o| o.centre_distance_m(a_m) > o.radius_m);
        }
        let dir = [dx / d, dy / d];
        self.others()
            .all(|o| o.ray_entry_m(a_m, dir).is_none_or(|t| t > d))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::world::Cell;

    fn room() -> World {
        let mut w = World::new(0.05, 0.0, 0.0, 200, 200, Cell::Wall).unwrap();
        w.fill_cells(1, 1, 199, 199, Cell::Free);
        w
    }

    fn disc(x: f64, y: f64) -> Disc {
        Disc {
            centre_m: [x, y],
            radius_m: 0.25,
        }
    }

    #[test]
    fn ray_entry_is_the_analytic_intersection() {
        let d = disc(3.0, 1.0);
        // Along +x from the origin at height 1: enters at x = 2.75.
        assert!((d.ray_entry_m([0.0, 1.0], [1.0, 0.0]).unwrap() - 2.75).abs() < 1e-12);
        // Offset by 0.15: enters at 3 - sqrt(0.25² - 0.15²) = 2.8.
        assert!((d.ray_entry_m([0.0, 1.15], [1.0, 0.0]).unwrap() - 2.8).abs() < 1e-12);
        assert_eq!(d.ray_entry_m([0.0, 1.3], [1.0, 0.0]), None);
        assert_eq!(d.ray_entry_m([4.0, 1.0], [1.0, 0.0]), None, "behind");
        assert_eq!(d.ray_entry_m([3.1, 1.0], [1.0, 0.0]), Some(0.0), "inside");
    }

    #[test]
    fn cast_takes_the_nearer_of_wall_and_robot_and_never_the_observer() {
        let w = room();
        let bodies = [disc(2.0, 5.0), disc(6.0, 5.0)];
        // Robot 0 looks along +x from its centre: robot 1's disc at 5.75, not the wall
        // (9.95) and not its own body.
        let from0 = Scene::new(&w, &bodies, 0);
        let r = from0.cast([2.0, 5.0], 0.0, 30.0).unwrap();
        assert!((r - 3.75).abs() < 1e-12, "{r}");
        // Looking the other way: the west wall's inner face at 0.05.
        let r = from0.cast([2.0, 5.0], std::f64::consts::PI, 30.0).unwrap();
        assert!((r - 1.95).abs() < 1e-9, "{r}");
        // Out of range: nothing.
        assert_eq!(from0.cast([2.0, 5.0], 0.0, 3.0), None);
        // Robot 1 looks back at robot 0.
        let from1 = Scene::new(&w, &bodies, 1);
        let r = from1.cast([6.0, 5.0], std::f64::consts::PI, 30.0).unwrap();
        assert!((r - 3.75).abs() < 1e-9, "{r}");
        // The grid alone.
        let r = Scene::world_only(&w).cast([2.0, 5.0], 0.0, 30.0).unwrap();
        assert!((r - 7.95).abs() < 1e-9, "{r}");
        assert!(!from0.line_of_sight([2.0, 5.0], [8.0, 5.0]));
        assert!(from0.line_of_sight([2.0, 5.0], [5.0, 5.0]));
        assert!(from0.line_of_sight([2.0, 5.0], [8.0, 6.0]));
    }

    #[test]
    fn blocked_stops_approach_but_lets_overlapping_bodies_part() {
        let w = room();
        let bodies = [disc(2.0, 5.0), disc(2.6, 5.0)];
        let s = Scene::new(&w, &bodies, 0);
        let b = s.blocked([2.0, 5.0], [2.11, 5.0], 0.25);
        assert_eq!((b.world, b.robot), (false, true));
        assert!(!s.blocked([2.0, 5.0], [2.09, 5.0], 0.25).any());
        let overlapping = [disc(2.0, 5.0), disc(2.3, 5.0)];
        let s = Scene::new(&w, &overlapping, 0);
        assert!(!s.blocked([2.0, 5.0], [1.98, 5.0], 0.25).any(), "parting");
        assert!(s.blocked([2.0, 5.0], [2.02, 5.0], 0.25).robot, "closing");
        assert!(
            Scene::world_only(&w)
                .blocked([0.4, 5.0], [0.2, 5.0], 0.25)
                .world
        );
    }
}
