//! The synthetic drive's analytic world: a rectangular room with a rectangular pillar in
//! the middle, made of line segments that a laser ray-casts against.

/// A wall segment in the world frame (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub a: (f64, f64),
    pub b: (f64, f64),
}

/// Room of `width_m` x `height_m` centred on the origin, with a `pillar_width_m` x
/// `pillar_height_m` pillar centred on the origin too (so a loop around it gives the scan
/// matcher structure in every direction).
#[derive(Debug, Clone, PartialEq)]
pub struct RoomWorld {
    pub width_m: f64,
    pub height_m: f64,
    pub pillar_width_m: f64,
    pub pillar_height_m: f64,
    segments: Vec<Segment>,
}

fn rectangle(half_w: f64, half_h: f64) -> [Segment; 4] {
    let corners = [
        (-half_w, -half_h),
        (half_w, -half_h),
        (half_w, half_h),
        (-half_w, half_h),
    ];
    [0, 1, 2, 3].map(|i| Segment {
        a: corners[i],
        b: corners[(i + 1) % 4],
    })
}

impl RoomWorld {
    pub fn new(width_m: f64, height_m: f64, pillar_width_m: f64, pillar_height_m: f64) -> Self {
        let mut segments = rectangle(width_m / 2.0, height_m / 2.0).to_vec();
        if pillar_width_m > 0.0 && pillar_height_m > 0.0 {
            segments.extend(rectangle(pillar_width_m / 2.0, pillar_height_m / 2.0));
        }
        Self {
            width_m,
            height_m,
            pillar_width_m,
            pillar_height_m,
            segments,
        }
    }

    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Distance along the ray from `origin` in direction `angle_rad` to the nearest wall,
    /// or `None` if no wall is hit within `max_m`.
    pub fn cast(&self, origin: (f64, f64), angle_rad: f64, max_m: f64) -> Option<f64> {
        let dir = (angle_rad.cos(), angle_rad.sin());
        let mut best: Option<f64> = None;
        for seg in &self.segments {
            let e = (seg.b.0 - seg.a.0, seg.b.1 - seg.a.1);
            let denom = cross(dir, e);
            if denom.abs() < 1e-12 {
                continue; // parallel
            }
            let w = (seg.a.0 - origin.0, seg.a.1 - origin.1);
            let t = cross(w, e) / denom; // along the ray
            let u = cross(w, dir) / denom; // along the segment
            if t > 1e-9 && (0.0..=1.0).contains(&u) && t <= max_m && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
        best
    }

    /// Whether a disc of `radius_m` at `p` is free of walls and the pillar.
    pub fn is_free(&self, p: (f64, f64), radius_m: f64) -> bool {
        let inside_room = p.0.abs() <= self.width_m / 2.0 - radius_m
            && p.1.abs() <= self.height_m / 2.0 - radius_m;
        let in_pillar = p.0.abs() < self.pillar_width_m / 2.0 + radius_m
            && p.1.abs() < self.pillar_height_m / 2.0 + radius_m;
        inside_room && !in_pillar
    }
}

fn cross(a: (f64, f64), b: (f64, f64)) -> f64 {
    a.0 * b.1 - a.1 * b.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_hit_the_nearest_wall() {
        let world = RoomWorld::new(10.0, 8.0, 2.0, 2.0);
        // From (3, 0) looking +x: east wall at x = 5.
        let d = world.cast((3.0, 0.0), 0.0, 20.0).unwrap();
        assert!((d - 2.0).abs() < 1e-9, "{d}");
        // Looking -x: pillar face at x = 1.
        let d = world.cast((3.0, 0.0), std::f64::consts::PI, 20.0).unwrap();
        assert!((d - 2.0).abs() < 1e-9, "{d}");
        // Max range cuts.
        assert!(world.cast((3.0, 0.0), 0.0, 1.5).is_none());
    }

    #[test]
    fn free_space_excludes_walls_and_pillar() {
        let world = RoomWorld::new(10.0, 8.0, 2.0, 2.0);
        assert!(world.is_free((3.0, 0.0), 0.2));
        assert!(!world.is_free((0.5, 0.0), 0.2));
        assert!(!world.is_free((4.9, 0.0), 0.2));
    }
}
