//! Where the robots of a mission start: the one place for the deployment rule.
//!
//! A search-and-rescue team puts its robots down at the home point side by side, all
//! facing into the site, so no robot starts with another in front of its laser:
//!
//! 1. a site whose marks list explicit start poses (`marks.starts`) gives the first robots
//!    those poses, unchanged (each must be free of walls and of the other starts);
//! 2. the heading of the others is away from the *home wall*, the part of the site's
//!    outer wall nearest to home ([`away_from_home_wall`]);
//! 3. they stand abreast on the line through home across that heading, `spacing_m` between
//!    centres, robot 1 on the right, the row centred on home;
//! 4. every slot is checked against the grid (a disc of radius + `clearance_m` free of
//!    walls, rubble and unknown, on the stretch of the line connected to the row's centre)
//!    and against the robots already placed (centres at least `spacing_m` apart); a
//!    blocked slot moves along the line to the nearest free one and the move is listed in
//!    [`Deployment::shifted`];
//! 5. robots that do not fit on the line form further rows, `spacing_m` deeper into the
//!    site and offset by half a spacing (they then stand behind a gap of the row ahead),
//!    while the way from home into the site is open;
//! 6. a crowd the rows cannot hold takes the nearest free poses in sight of home (rings
//!    0.2 m apart), same heading, listed as moved.
//!
//! A pure function of the site and the count: the same site gives the same poses.

use meshslam_slam::Pose2;

use super::{Cell, Marks, World};

/// The deployment rule's distances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartRule {
    /// Between the centres of neighbours in a row, and between rows.
    pub spacing_m: f64,
    /// Free floor around each body, beyond its radius.
    pub clearance_m: f64,
}

impl Default for StartRule {
    fn default() -> Self {
        Self {
            spacing_m: 0.9,
            clearance_m: 0.15,
        }
    }
}

/// The start poses of a mission, robot 1 first.
#[derive(Debug, Clone, PartialEq)]
pub struct Deployment {
    pub poses: Vec<Pose2>,
    /// The heading of the rule (away from the home wall).
    pub heading_rad: f64,
    /// Robots the rule could not put in their slot: (robot index, metres moved: along the
    /// line, plus the depth of a row behind; for a ring pose its distance from home).
    pub shifted: Vec<(usize, f64)>,
}

/// Why no deployment exists.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StartError {
    #[error("marks.starts[{index}] ({x_m}, {y_m}) is not free for a robot of radius {radius_m} m")]
    NotFree {
        index: usize,
        x_m: f64,
        y_m: f64,
        radius_m: f64,
    },
    #[error("marks.starts[{index}] overlaps marks.starts[{other}]")]
    Overlap { index: usize, other: usize },
    #[error("only {placed} free start poses near home for {wanted} robots")]
    NoRoom { placed: usize, wanted: usize },
}

const STEP_M: f64 = 0.05;
/// How far from home a row may reach sideways.
const REACH_M: f64 = 10.0;
const MAX_ROWS: usize = 8;

/// Start poses for `n` robots of `radius_m` on the site `world` + `marks`.
///
/// # Errors
/// An explicit start that is not free or overlaps another; fewer free slots than robots.
pub fn deploy(
    world: &World,
    marks: &Marks,
    n: usize,
    radius_m: f64,
    rule: StartRule,
) -> Result<Deployment, StartError> {
    let mut placed: Vec<Pose2> = Vec::with_capacity(n);
    for (index, p) in marks.starts.iter().take(n).enumerate() {
        if !world.disc_is_free(p.x_m, p.y_m, radius_m) {
            return Err(StartError::NotFree {
                index,
                x_m: p.x_m,
                y_m: p.y_m,
                radius_m,
            });
        }
        if let Some(other) = placed
            .iter()
            .position(|q| (q.x_m - p.x_m).hypot(q.y_m - p.y_m) < 2.0 * radius_m)
        {
            return Err(StartError::Overlap { index, other });
        }
        placed.push(*p);
    }
    let home = marks.home;
    let heading_rad = away_from_home_wall(world, [home.x_m, home.y_m]);
    let (s, c) = heading_rad.sin_cos();
    let (ahead, left) = ([c, s], [-s, c]);
    let at = |depth_m: f64, lateral_m: f64| {
        [
            home.x_m + depth_m * ahead[0] + lateral_m * left[0],
            home.y_m + depth_m * ahead[1] + lateral_m * left[1],
        ]
    };
    let body_r = radius_m + rule.clearance_m;
    let mut shifted = Vec::new();
    for row in 0..MAX_ROWS {
        if placed.len() >= n {
            break;
        }
        let depth_m = row as f64 * rule.spacing_m;
        // The row is used only while the way from home straight into the site is open.
        if !open_between(world, |t| at(t, 0.0), 0.0, depth_m, radius_m) {
            break;
        }
        let free = |lateral_m: f64| {
            let p = at(depth_m, lateral_m);
            world.disc_is_free(p[0], p[1], body_r)
        };
        let Some((lo, hi)) = free_stretch(free, row_centre(row, rule)) else {
            continue;
        };
        let fit = ((hi - lo) / rule.spacing_m).floor() as usize + 1;
        let m = fit.min(n - placed.len());
        // The rule's slots: centred on the row's centre (half a spacing aside on odd
        // rows), robot 1 on the right; the row slides into the stretch if it must.
        let half = (m as f64 - 1.0) / 2.0 * rule.spacing_m;
        let centre = row_centre(row, rule);
        let fitted = centre.clamp(lo + half, (hi - half).max(lo + half));
        for k in 0..m {
            let rule_slot = centre - half + k as f64 * rule.spacing_m;
            let wanted = fitted - half + k as f64 * rule.spacing_m;
            let taken = |lateral_m: f64| {
                let p = at(depth_m, lateral_m);
                placed
                    .iter()
                    .any(|q| (q.x_m - p[0]).hypot(q.y_m - p[1]) < rule.spacing_m - 1e-9)
            };
            let Some(lateral_m) = nearest_slot(wanted, lo, hi, |o| free(o) && !taken(o)) else {
                continue;
            };
            let moved_m = (lateral_m - rule_slot).abs() + depth_m;
            if moved_m > 1e-6 {
                shifted.push((placed.len(), moved_m));
            }
            let p = at(depth_m, lateral_m);
            placed.push(Pose2::new(p[0], p[1], heading_rad));
        }
    }
    // Last resort for a crowd the rows cannot hold: rings round home (0.2 m apart).
    'ring: for ring in 1..=(REACH_M / 0.2) as u32 {
        if placed.len() >= n {
            break;
        }
        let r = f64::from(ring) * 0.2;
        let around = 8 * ring;
        for k in 0..around {
            let a = f64::from(k) / f64::from(around) * std::f64::consts::TAU;
            let p = [home.x_m + r * a.cos(), home.y_m + r * a.sin()];
            let clear = world.disc_is_free(p[0], p[1], body_r)
                && world.line_of_sight([home.x_m, home.y_m], p)
                && placed
                    .iter()
                    .all(|q| (q.x_m - p[0]).hypot(q.y_m - p[1]) >= rule.spacing_m - 1e-9);
            if clear {
                shifted.push((placed.len(), r));
                placed.push(Pose2::new(p[0], p[1], heading_rad));
                if placed.len() == n {
                    break 'ring;
                }
            }
        }
    }
    if placed.len() < n {
        return Err(StartError::NoRoom {
            placed: placed.len(),
            wanted: n,
        });
    }
    Ok(Deployment {
        poses: placed,
        heading_rad,
        shifted,
    })
}

fn row_centre(row: usize, rule: StartRule) -> f64 {
    if row.is_multiple_of(2) {
        0.0
    } else {
        0.5 * rule.spacing_m
    }
}

/// Away from the *home wall*, the stretch of the site's outer wall nearest to `home_m`:
/// rays from home every 5°, each followed through walls and rooms to the first cell
/// outside the site ([`Cell::Unknown`] or off the grid); the heading is the ray opposite
/// the shortest (the first of equal ones), in `(-π, π]`. An inner wall close to home does
/// not count: the site lies beyond it.
#[must_use]
pub fn away_from_home_wall(world: &World, home_m: [f64; 2]) -> f64 {
    const RAYS: u32 = 72;
    let far_m = world.size_m()[0].hypot(world.size_m()[1]);
    let mut best: Option<(f64, u32)> = None;
    for k in 0..RAYS {
        let angle = f64::from(k) * std::f64::consts::TAU / f64::from(RAYS);
        let out_m = to_outside_m(world, home_m, angle, far_m);
        if best.is_none_or(|(r, _)| out_m < r - 1e-9) {
            best = Some((out_m, k));
        }
    }
    let k = best.map_or(RAYS / 2, |(_, k)| (k + RAYS / 2) % RAYS);
    let h = f64::from(k) * std::f64::consts::TAU / f64::from(RAYS);
    if h > std::f64::consts::PI {
        h - std::f64::consts::TAU
    } else {
        h
    }
}

/// Distance along the ray to the first cell outside the site: unknown, or off the grid.
fn to_outside_m(world: &World, from_m: [f64; 2], angle_rad: f64, far_m: f64) -> f64 {
    let (s, c) = angle_rad.sin_cos();
    let mut last_m = 0.0;
    let mut out = None;
    world.traverse(from_m, [c, s], far_m, |ix, iy, t| {
        last_m = t;
        if world.cell(ix, iy) == Cell::Unknown {
            out = Some(t);
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    });
    out.unwrap_or(last_m + world.resolution_m())
}

/// Whether a disc of `radius_m` is free at every step of `path(t)`, `t` from `t0` to `t1`.
fn open_between(
    world: &World,
    path: impl Fn(f64) -> [f64; 2],
    t0: f64,
    t1: f64,
    radius_m: f64,
) -> bool {
    let steps = ((t1 - t0) / STEP_M).ceil() as usize;
    (0..=steps).all(|i| {
        let p = path((t0 + i as f64 * STEP_M).min(t1));
        world.disc_is_free(p[0], p[1], radius_m)
    })
}

/// The free stretch `[lo, hi]` of offsets (steps of 5 cm) around the free offset nearest
/// `around_m`: contiguous, so it never reaches through a wall.
fn free_stretch(free: impl Fn(f64) -> bool, around_m: f64) -> Option<(f64, f64)> {
    let max = (REACH_M / STEP_M) as i64;
    let start = (around_m / STEP_M).round() as i64;
    let seed = (0..=max)
        .flat_map(|d| [start + d, start - d])
        .find(|&k| k.abs() <= max && free(k as f64 * STEP_M))?;
    let (mut lo, mut hi) = (seed, seed);
    while lo > -max && free((lo - 1) as f64 * STEP_M) {
        lo -= 1;
    }
    while hi < max && free((hi + 1) as f64 * STEP_M) {
        hi += 1;
    }
    Some((lo as f64 * STEP_M, hi as f64 * STEP_M))
}

/// The offset in `[lo, hi]` nearest `wanted` (steps of 5 cm from it; the right side
/// first on a tie) that `ok` accepts.
fn nearest_slot(wanted: f64, lo: f64, hi: f64, ok: impl Fn(f64) -> bool) -> Option<f64> {
    let max = ((hi - lo) / STEP_M).ceil() as i64 + 1;
    (0..=max)
        .flat_map(|d| [wanted - d as f64 * STEP_M, wanted + d as f64 * STEP_M])
        .find(|&o| o >= lo - 1e-9 && o <= hi + 1e-9 && ok(o))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::generate::{WorldKind, generate};

    fn room(w_m: f64, h_m: f64) -> World {
        // A free room with a 0.3 m wall round it; origin at (0, 0).
        let res = 0.05;
        let (w, h) = ((w_m / res).round() as i64, (h_m / res).round() as i64);
        let mut world = World::new(res, 0.0, 0.0, w as usize, h as usize, Cell::Free).unwrap();
        let t = 6;
        world.fill_cells(0, 0, w, t, Cell::Wall);
        world.fill_cells(0, h - t, w, h, Cell::Wall);
        world.fill_cells(0, 0, t, h, Cell::Wall);
        world.fill_cells(w - t, 0, w, h, Cell::Wall);
        world
    }

    fn apart(poses: &[Pose2], min_m: f64) -> bool {
        poses.iter().enumerate().all(|(i, p)| {
            poses[i + 1..]
                .iter()
                .all(|q| (p.x_m - q.x_m).hypot(p.y_m - q.y_m) >= min_m - 1e-9)
        })
    }

    #[test]
    fn abreast_facing_away_from_the_home_wall() {
        let world = room(10.0, 8.0);
        let marks = Marks::home_only(Pose2::new(1.5, 4.0, 2.0));
        let d = deploy(&world, &marks, 3, 0.25, StartRule::default()).unwrap();
        // West wall nearest: facing east; a row across (x constant), robot 1 on the right.
        assert!(d.heading_rad.abs() < 1e-9, "{d:?}");
        assert!(d.shifted.is_empty(), "{d:?}");
        let ys: Vec<f64> = d.poses.iter().map(|p| p.y_m).collect();
        assert!(
            (ys[0] - 3.1).abs() < 1e-9 && (ys[1] - 4.0).abs() < 1e-9,
            "{ys:?}"
        );
        assert!((ys[2] - 4.9).abs() < 1e-9, "{ys:?}");
        assert!(
            d.poses
                .iter()
                .all(|p| (p.x_m - 1.5).abs() < 1e-9 && p.theta_rad == 0.0),
            "{d:?}"
        );
        // Nobody stands in front of anybody's laser.
        assert!(apart(&d.poses, 0.9));
    }

    #[test]
    fn a_blocked_slot_moves_along_the_line_and_is_listed() {
        let mut world = room(10.0, 8.0);
        // A pillar on robot 1's slot (1.5, 3.1).
        world.fill_cells(26, 58, 34, 66, Cell::Rubble);
        let marks = Marks::home_only(Pose2::new(1.5, 4.0, 0.0));
        let d = deploy(&world, &marks, 3, 0.25, StartRule::default()).unwrap();
        assert!(!d.shifted.is_empty(), "{d:?}");
        for p in &d.poses {
            assert!(world.disc_is_free(p.x_m, p.y_m, 0.4), "{p:?}");
        }
        assert!(apart(&d.poses, 0.9), "{d:?}");
    }

    #[test]
    fn explicit_starts_are_kept_and_the_rest_avoid_them() {
        let world = room(10.0, 8.0);
        let mut marks = Marks::home_only(Pose2::new(1.5, 4.0, 0.0));
        marks.starts = vec![Pose2::new(1.5, 4.0, 1.0)];
        let d = deploy(&world, &marks, 3, 0.25, StartRule::default()).unwrap();
        assert_eq!(d.poses[0], Pose2::new(1.5, 4.0, 1.0));
        assert!(apart(&d.poses, 0.9), "{d:?}");
        marks.starts = vec![Pose2::new(0.1, 4.0, 0.0)];
        assert!(matches!(
            deploy(&world, &marks, 1, 0.25, StartRule::default()),
            Err(StartError::NotFree { index: 0, .. })
        ));
    }

    #[test]
    fn the_soaks_sixteen_robots_find_room_in_the_office() {
        let site = generate(WorldKind::Office, 2, "t").unwrap();
        let d = deploy(&site.world, &site.marks, 16, 0.25, StartRule::default()).unwrap();
        assert!(apart(&d.poses, 0.9), "{d:?}");
        for p in &d.poses {
            assert!(site.world.disc_is_free(p.x_m, p.y_m, 0.4), "{p:?}");
        }
    }

    #[test]
    fn many_robots_fill_rows_into_the_site() {
        let world = room(6.0, 3.0);
        let marks = Marks::home_only(Pose2::new(1.0, 1.5, 0.0));
        let d = deploy(&world, &marks, 6, 0.25, StartRule::default()).unwrap();
        assert_eq!(d.poses.len(), 6);
        assert!(apart(&d.poses, 0.9), "{d:?}");
        for p in &d.poses {
            assert!(world.disc_is_free(p.x_m, p.y_m, 0.4), "{p:?}");
        }
        assert!(matches!(
            deploy(&world, &marks, 60, 0.25, StartRule::default()),
            Err(StartError::NoRoom { wanted: 60, .. })
        ));
    }

    #[test]
    fn the_shipped_worlds_deploy_three_robots_facing_into_the_site() {
        for (kind, seed) in [
            (WorldKind::Small, 1),
            (WorldKind::Office, 2),
            (WorldKind::Collapsed, 3),
        ] {
            let site = generate(kind, seed, "t").unwrap();
            let d = deploy(&site.world, &site.marks, 3, 0.25, StartRule::default()).unwrap();
            // Home is 1.2 m inside the west wall: facing east.
            assert!(d.heading_rad.abs() < 1e-9, "{kind:?}: {d:?}");
            assert!(apart(&d.poses, 0.9), "{kind:?}: {d:?}");
        }
    }
}
