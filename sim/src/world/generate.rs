//! A seeded procedural generator of collapsed buildings: rooms (binary space partition),
//! an office corridor, doorways, collapsed wall sections, rubble clutter, blocked doorways,
//! a home point with docks, objects of interest (victims, hazards) and danger zones.
//!
//! Deterministic for a seed: all geometry is integer cells and all randomness comes from
//! one `ChaCha8Rng` drawn in a fixed order. Every object of interest is placed on a cell
//! that a robot of the configured radius can reach from home ([`Reachability`]), and a
//! doorway is only blocked when that keeps at least `min_reach_kept` of the reachable area.

use meshslam_slam::Pose2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::files::{Generated, Site};
use super::{Cell, DangerZone, Marks, ObjectKind, ObjectOfInterest, Reachability, World};

/// The kinds of site the generator makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum WorldKind {
    /// 20 m x 15 m, a handful of rooms, light damage.
    Small,
    /// 40 m x 30 m office: a central corridor with rooms either side, moderate damage.
    Office,
    /// 80 m x 60 m collapsed site: large and small rooms, heavy damage.
    Collapsed,
}

/// The example worlds shipped under `sim/worlds/`: (file stem, kind, seed).
pub const SHIPPED: [(&str, WorldKind, u64); 3] = [
    ("small", WorldKind::Small, 1),
    ("office", WorldKind::Office, 2),
    ("collapsed", WorldKind::Collapsed, 3),
];

/// Where the shipped worlds live in the source tree.
#[must_use]
pub fn shipped_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds")
}

/// Everything the generator can be told.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneratorParams {
    pub building_m: [f64; 2],
    pub resolution_m: f64,
    /// Unknown border around the building.
    pub margin_m: f64,
    pub outer_wall_m: f64,
    pub inner_wall_m: f64,
    pub min_room_m: f64,
    pub max_room_m: f64,
    /// Probability that a room between `min` and `max` size is split further.
    pub split_probability: f64,
    /// Width of the central corridor (office layout); `None` = plain partition.
    pub corridor_m: Option<f64>,
    pub door_width_m: [f64; 2],
    /// Extra door between two adjacent rooms (beyond the one per split), probability.
    pub extra_door_probability: f64,
    /// Collapsed wall sections: how many, and their length range.
    pub holes: usize,
    pub hole_length_m: [f64; 2],
    pub rubble_blobs: usize,
    pub rubble_radius_m: [f64; 2],
    /// Fraction of doorways to block with rubble (subject to `min_reach_kept`).
    pub blocked_door_fraction: f64,
    pub min_reach_kept: f64,
    pub victims: usize,
    pub hazards: usize,
    pub danger_zones: usize,
    pub docks: usize,
    /// Robot radius for the reachability guarantee.
    pub robot_radius_m: f64,
}

impl WorldKind {
    /// The generator settings of this kind.
    #[must_use]
    pub fn params(self) -> GeneratorParams {
        let base = GeneratorParams {
            building_m: [20.0, 15.0],
            resolution_m: 0.05,
            margin_m: 1.0,
            outer_wall_m: 0.3,
            inner_wall_m: 0.15,
            min_room_m: 3.0,
            max_room_m: 7.0,
            split_probability: 0.5,
            corridor_m: None,
            door_width_m: [0.9, 1.2],
            extra_door_probability: 0.2,
            holes: 1,
            hole_length_m: [0.8, 2.0],
            rubble_blobs: 12,
            rubble_radius_m: [0.15, 0.5],
            blocked_door_fraction: 0.1,
            min_reach_kept: 0.9,
            victims: 3,
            hazards: 1,
            danger_zones: 1,
            docks: 1,
            robot_radius_m: crate::robot::DiffDriveParams::default().radius_m,
        };
        match self {
            WorldKind::Small => base,
            WorldKind::Office => GeneratorParams {
                building_m: [40.0, 30.0],
                max_room_m: 6.0,
                corridor_m: Some(2.0),
                holes: 3,
                rubble_blobs: 40,
                blocked_door_fraction: 0.15,
                victims: 6,
                hazards: 2,
                danger_zones: 2,
                docks: 2,
                ..base
            },
            WorldKind::Collapsed => GeneratorParams {
                building_m: [80.0, 60.0],
                max_room_m: 12.0,
                split_probability: 0.6,
                holes: 14,
                hole_length_m: [0.8, 3.0],
                rubble_blobs: 260,
                rubble_radius_m: [0.15, 0.8],
                blocked_door_fraction: 0.3,
                min_reach_kept: 0.93,
                victims: 12,
                hazards: 4,
                danger_zones: 5,
                docks: 2,
                ..base
            },
        }
    }
}

/// The generator could not make a site from its parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenerateError {
    #[error("invalid generator parameters: {0}")]
    Params(String),
    #[error("no room for {0} (seed {1}): the reachable area is too small")]
    NoRoom(&'static str, u64),
}

/// Generates the site of `kind` for `seed`, named `name`.
///
/// # Errors
/// When the parameters are inconsistent or the reachable area cannot hold the marks.
pub fn generate(kind: WorldKind, seed: u64, name: &str) -> Result<Site, GenerateError> {
    let mut site = generate_with(&kind.params(), seed, name)?;
    site.generated = Some(Generated { kind, seed });
    Ok(site)
}

/// An axis-aligned rectangle of cells `[x0, x1) x [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect {
    x0: i64,
    y0: i64,
    x1: i64,
    y1: i64,
}

/// A wall between two regions: cells `[pos, pos + thick)` across, `[start, end)` along.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WallSeg {
    vertical: bool,
    pos: i64,
    thick: i64,
    start: i64,
    end: i64,
}

/// An opening in a wall: along-wall cells `[at, at + len)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Door {
    wall: WallSeg,
    at: i64,
    len: i64,
}

impl Door {
    fn rect(&self) -> Rect {
        let w = self.wall;
        if w.vertical {
            Rect {
                x0: w.pos,
                y0: self.at,
                x1: w.pos + w.thick,
                y1: self.at + self.len,
            }
        } else {
            Rect {
                x0: self.at,
                y0: w.pos,
                x1: self.at + self.len,
                y1: w.pos + w.thick,
            }
        }
    }
    fn centre(&self) -> (i64, i64) {
        let r = self.rect();
        ((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2)
    }
}

struct Gen<'a> {
    p: &'a GeneratorParams,
    rng: ChaCha8Rng,
    world: World,
    walls: Vec<WallSeg>,
    doors: Vec<Door>,
}

fn cells(m: f64, res: f64) -> i64 {
    (m / res).round() as i64
}

fn round_mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// Generates a site from explicit parameters.
///
/// # Errors
/// When the parameters are inconsistent or the reachable area cannot hold the marks.
pub fn generate_with(p: &GeneratorParams, seed: u64, name: &str) -> Result<Site, GenerateError> {
    check_params(p)?;
    let res = p.resolution_m;
    let margin = cells(p.margin_m, res);
    let (bw, bh) = (cells(p.building_m[0], res), cells(p.building_m[1], res));
    let (w, h) = ((bw + 2 * margin) as usize, (bh + 2 * margin) as usize);
    let world = World::new(res, 0.0, 0.0, w, h, Cell::Unknown)
        .map_err(|e| GenerateError::Params(e.to_string()))?;
    let mut g = Gen {
        p,
        rng: ChaCha8Rng::seed_from_u64(seed),
        world,
        walls: Vec::new(),
        doors: Vec::new(),
    };
    let outer = Rect {
        x0: margin,
        y0: margin,
        x1: margin + bw,
        y1: margin + bh,
    };
    g.world
        .fill_cells(outer.x0, outer.y0, outer.x1, outer.y1, Cell::Wall);
    let ow = cells(p.outer_wall_m, res);
    let inner = Rect {
        x0: outer.x0 + ow,
        y0: outer.y0 + ow,
        x1: outer.x1 - ow,
        y1: outer.y1 - ow,
    };
    g.world
        .fill_cells(inner.x0, inner.y0, inner.x1, inner.y1, Cell::Free);

    let home = g.layout(inner);
    g.place_doors();
    let home_m = g.world.cell_centre_m(home.0, home.1);
    g.collapse_walls(home);
    g.scatter_rubble(home);
    g.block_doors(home_m);
    let reach = Reachability::compute(&g.world, home_m, p.robot_radius_m);
    let marks = g.place_marks(&reach, home, seed)?;
    Ok(Site {
        name: name.to_owned(),
        generated: None,
        world: g.world,
        marks,
    })
}

fn check_params(p: &GeneratorParams) -> Result<(), GenerateError> {
    let bad = |what: &str| Err(GenerateError::Params(what.to_owned()));
    if !(p.resolution_m > 0.0 && p.resolution_m.is_finite()) {
        return bad("resolution_m must be > 0");
    }
    if p.min_room_m < 2.0 * p.robot_radius_m + 0.5 || p.max_room_m < 2.0 * p.min_room_m {
        return bad("need min_room_m > robot diameter + 0.5 and max_room_m >= 2 * min_room_m");
    }
    if p.building_m[0] < 2.0 * p.min_room_m || p.building_m[1] < 2.0 * p.min_room_m {
        return bad("building smaller than two rooms");
    }
    if p.door_width_m[0] < 2.0 * p.robot_radius_m || p.door_width_m[1] < p.door_width_m[0] {
        return bad("doors must let the robot through (door_width_m >= robot diameter)");
    }
    let fractions = [
        p.min_reach_kept,
        p.blocked_door_fraction,
        p.split_probability,
        p.extra_door_probability,
    ];
    if !fractions.iter().all(|f| (0.0..=1.0).contains(f)) {
        return bad("fractions must be in [0, 1]");
    }
    Ok(())
}

impl Gen<'_> {
    fn c(&self, m: f64) -> i64 {
        cells(m, self.p.resolution_m)
    }

    fn range_cells(&mut self, m: [f64; 2]) -> i64 {
        let (a, b) = (self.c(m[0]), self.c(m[1]));
        if b > a {
            self.rng.random_range(a..=b)
        } else {
            a
        }
    }

    fn wall(&mut self, seg: WallSeg) {
        let r = if seg.vertical {
            (seg.pos, seg.start, seg.pos + seg.thick, seg.end)
        } else {
            (seg.start, seg.pos, seg.end, seg.pos + seg.thick)
        };
        self.world.fill_cells(r.0, r.1, r.2, r.3, Cell::Wall);
        self.walls.push(seg);
    }

    /// Walls of the rooms; returns the home cell.
    fn layout(&mut self, inner: Rect) -> (i64, i64) {
        let t = self.c(self.p.inner_wall_m);
        let Some(corridor_m) = self.p.corridor_m else {
            self.partition(inner);
            let y = (inner.y0 + inner.y1) / 2;
            return self.free_spot_near(inner.x0 + self.c(1.2), y);
        };
        let c = self.c(corridor_m);
        let jitter = self.c(1.0);
        let mid = (inner.y0 + inner.y1 - c) / 2 + self.rng.random_range(-jitter..=jitter);
        let below = WallSeg {
            vertical: false,
            pos: mid - t,
            thick: t,
            start: inner.x0,
            end: inner.x1,
        };
        let above = WallSeg {
            vertical: false,
            pos: mid + c,
            thick: t,
            start: inner.x0,
            end: inner.x1,
        };
        self.wall(below);
        self.wall(above);
        for (band, corridor_wall) in [
            (
                Rect {
                    y1: mid - t,
                    ..inner
                },
                below,
            ),
            (
                Rect {
                    y0: mid + c + t,
                    ..inner
                },
                above,
            ),
        ] {
            // Rooms side by side along the corridor, each with a door onto it.
            let (min, max) = (
                self.c(self.p.min_room_m),
                self.c(self.p.max_room_m) / 2 + self.c(1.0),
            );
            let mut x = band.x0;
            while x < band.x1 {
                let left = band.x1 - x;
                let width = if left < 2 * min + t {
                    left
                } else {
                    self.rng.random_range(min..=max.min(left - min - t))
                };
                let room = Rect {
                    x0: x,
                    x1: x + width,
                    ..band
                };
                let seg = WallSeg {
                    start: room.x0,
                    end: room.x1,
                    ..corridor_wall
                };
                self.door_in(seg);
                if room.x1 < band.x1 {
                    let side = WallSeg {
                        vertical: true,
                        pos: room.x1,
                        thick: t,
                        start: band.y0,
                        end: band.y1,
                    };
                    self.wall(side);
                }
                self.partition(room);
                x = room.x1 + t;
            }
        }
        self.free_spot_near(inner.x0 + self.c(1.2), mid + c / 2)
    }

    /// Binary space partition of a room: each split is a wall with one door in it.
    fn partition(&mut self, r: Rect) {
        let (min, max) = (self.c(self.p.min_room_m), self.c(self.p.max_room_m));
        let t = self.c(self.p.inner_wall_m);
        let (w, h) = (r.x1 - r.x0, r.y1 - r.y0);
        let vertical = w >= h;
        let long = w.max(h);
        if long < 2 * min + t {
            return;
        }
        if long <= max && !self.rng.random_bool(self.p.split_probability) {
            return;
        }
        let (lo, hi) = if vertical { (r.x0, r.x1) } else { (r.y0, r.y1) };
        let pos = self.rng.random_range(lo + min..=hi - min - t);
        let seg = if vertical {
            WallSeg {
                vertical,
                pos,
                thick: t,
                start: r.y0,
                end: r.y1,
            }
        } else {
            WallSeg {
                vertical,
                pos,
                thick: t,
                start: r.x0,
                end: r.x1,
            }
        };
        self.wall(seg);
        // Doors go in after all walls exist (so none lands on a T-junction): remember it.
        self.doors.push(Door {
            wall: seg,
            at: -1,
            len: 0,
        });
        if vertical {
            self.partition(Rect { x1: pos, ..r });
            self.partition(Rect { x0: pos + t, ..r });
        } else {
            self.partition(Rect { y1: pos, ..r });
            self.partition(Rect { y0: pos + t, ..r });
        }
    }

    /// Queues a door for a wall segment (placed by [`Gen::place_doors`]).
    fn door_in(&mut self, seg: WallSeg) {
        self.doors.push(Door {
            wall: seg,
            at: -1,
            len: 0,
        });
    }

    /// Whether a door at `[at, at + len)` of `seg` opens onto free floor on both sides.
    fn door_fits(&self, seg: &WallSeg, at: i64, len: i64) -> bool {
        let clear = 2;
        for s in at - clear..at + len + clear {
            for side in [seg.pos - 1, seg.pos + seg.thick] {
                let (x, y) = if seg.vertical { (side, s) } else { (s, side) };
                if self.world.cell(x, y) != Cell::Free {
                    return false;
                }
            }
        }
        true
    }

    /// Cuts the queued doors (one per split wall or corridor room), and extra doors in
    /// some walls between side-by-side rooms.
    fn place_doors(&mut self) {
        let mut queued = std::mem::take(&mut self.doors);
        for wall in self.walls.clone() {
            if wall.thick == self.c(self.p.inner_wall_m)
                && !queued.iter().any(|d| d.wall == wall)
                && self.rng.random_bool(self.p.extra_door_probability)
            {
                queued.push(Door {
                    wall,
                    at: -1,
                    len: 0,
                });
            }
        }
        for d in queued {
            let seg = d.wall;
            let len = self.range_cells(self.p.door_width_m);
            let (lo, hi) = (seg.start + 2, seg.end - len - 2);
            if hi <= lo {
                continue;
            }
            let mut at = None;
            for _ in 0..40 {
                let a = self.rng.random_range(lo..hi);
                if self.door_fits(&seg, a, len) {
                    at = Some(a);
                    break;
                }
            }
            let at = at.or_else(|| (lo..hi).find(|&a| self.door_fits(&seg, a, len)));
            let Some(at) = at else { continue };
            let door = Door { wall: seg, at, len };
            let r = door.rect();
            self.world.fill_cells(r.x0, r.y0, r.x1, r.y1, Cell::Free);
            self.doors.push(door);
        }
    }

    /// A free cell near `(x, y)` with room for a robot and its docks (searched along y).
    fn free_spot_near(&self, x: i64, y: i64) -> (i64, i64) {
        let need = self.p.robot_radius_m * 2.5;
        for dy in 0..self.world.height() as i64 {
            for yy in [y + dy, y - dy] {
                let [cx, cy] = self.world.cell_centre_m(x, yy);
                if self.world.disc_is_free(cx, cy, need) {
                    return (x, yy);
                }
            }
        }
        (x, y)
    }

    fn near_home(&self, x: i64, y: i64, home: (i64, i64), m: f64) -> bool {
        let r = self.c(m);
        (x - home.0).pow(2) + (y - home.1).pow(2) < r * r
    }

    fn near_door(&self, x: i64, y: i64, m: f64) -> bool {
        let r = self.c(m);
        self.doors.iter().any(|d| {
            let (dx, dy) = d.centre();
            (x - dx).pow(2) + (y - dy).pow(2) < r * r
        })
    }

    /// A pile of rubble: a few overlapping discs around `(x, y)`, on free cells only.
    fn rubble_blob(&mut self, x: i64, y: i64, radius: i64) {
        let discs = self.rng.random_range(1..=4);
        for _ in 0..discs {
            let r = self.rng.random_range((radius / 2).max(1)..=radius.max(1));
            let ox = x + self.rng.random_range(-radius..=radius);
            let oy = y + self.rng.random_range(-radius..=radius);
            for cy in oy - r..=oy + r {
                for cx in ox - r..=ox + r {
                    if (cx - ox).pow(2) + (cy - oy).pow(2) <= r * r
                        && self.world.cell(cx, cy) == Cell::Free
                    {
                        self.world.set_cell(cx, cy, Cell::Rubble);
                    }
                }
            }
        }
    }

    /// Collapsed wall sections: gaps in inner walls with debris either side.
    fn collapse_walls(&mut self, home: (i64, i64)) {
        let t = self.c(self.p.inner_wall_m);
        let inner: Vec<WallSeg> = self
            .walls
            .iter()
            .copied()
            .filter(|w| w.thick == t)
            .collect();
        if inner.is_empty() {
            return;
        }
        for _ in 0..self.p.holes {
            let seg = inner[self.rng.random_range(0..inner.len())];
            let len = self.range_cells(self.p.hole_length_m);
            if seg.end - seg.start <= len + 4 {
                continue;
            }
            let at = self.rng.random_range(seg.start + 2..seg.end - len - 2);
            let door = Door { wall: seg, at, len };
            let r = door.rect();
            self.world.fill_cells(r.x0, r.y0, r.x1, r.y1, Cell::Free);
            let (cx, cy) = door.centre();
            let spread = self.c(0.6);
            for _ in 0..self.rng.random_range(1..=3) {
                let (bx, by) = if seg.vertical {
                    (
                        cx + self.rng.random_range(-spread..=spread),
                        self.rng.random_range(r.y0..r.y1),
                    )
                } else {
                    (
                        self.rng.random_range(r.x0..r.x1),
                        cy + self.rng.random_range(-spread..=spread),
                    )
                };
                let radius = self.range_cells([0.1, 0.3]);
                if !self.near_home(bx, by, home, 2.0) {
                    self.rubble_blob(bx, by, radius);
                }
            }
        }
    }

    /// Clutter: rubble piles on free floor, away from home and doorways.
    fn scatter_rubble(&mut self, home: (i64, i64)) {
        let (w, h) = (self.world.width() as i64, self.world.height() as i64);
        for _ in 0..self.p.rubble_blobs {
            let radius = self.range_cells(self.p.rubble_radius_m);
            for _ in 0..20 {
                let (x, y) = (self.rng.random_range(0..w), self.rng.random_range(0..h));
                if self.world.cell(x, y) != Cell::Free
                    || self.near_home(x, y, home, 2.5)
                    || self.near_door(x, y, 1.2 + 2.0 * radius as f64 * self.p.resolution_m)
                {
                    continue;
                }
                self.rubble_blob(x, y, radius);
                break;
            }
        }
    }

    /// Blocks some doorways with rubble, keeping at least `min_reach_kept` of the area a
    /// robot can reach from home.
    fn block_doors(&mut self, home_m: [f64; 2]) {
        let radius = self.p.robot_radius_m;
        let want = (self.doors.len() as f64 * self.p.blocked_door_fraction).round() as usize;
        if want == 0 {
            return;
        }
        let initial = Reachability::compute(&self.world, home_m, radius).count();
        let mut order: Vec<usize> = (0..self.doors.len()).collect();
        for i in (1..order.len()).rev() {
            order.swap(i, self.rng.random_range(0..=i));
        }
        let mut blocked = 0;
        for i in order {
            if blocked == want {
                break;
            }
            let r = self.doors[i].rect();
            let before = self.world.clone();
            self.world.fill_cells(r.x0, r.y0, r.x1, r.y1, Cell::Rubble);
            let (cx, cy) = self.doors[i].centre();
            let spill = self.range_cells([0.2, 0.4]);
            self.rubble_blob(cx, cy, spill);
            let now = Reachability::compute(&self.world, home_m, radius).count();
            if (now as f64) < self.p.min_reach_kept * initial as f64 || now == 0 {
                self.world = before;
            } else {
                blocked += 1;
            }
        }
    }

    /// A random reachable cell at least `home_m` from home and `apart_m` from `taken`.
    fn reachable_cell(
        &mut self,
        reach: &Reachability,
        home: (i64, i64),
        home_m: f64,
        apart_m: f64,
        taken: &[(i64, i64)],
    ) -> Option<(i64, i64)> {
        let (w, h) = (self.world.width() as i64, self.world.height() as i64);
        let apart = self.c(apart_m);
        for _ in 0..20_000 {
            let (x, y) = (self.rng.random_range(0..w), self.rng.random_range(0..h));
            if !reach.mask()[(y * w + x) as usize] || self.near_home(x, y, home, home_m) {
                continue;
            }
            if taken
                .iter()
                .any(|&(tx, ty)| (tx - x).pow(2) + (ty - y).pow(2) < apart * apart)
            {
                continue;
            }
            return Some((x, y));
        }
        None
    }

    fn place_marks(
        &mut self,
        reach: &Reachability,
        home: (i64, i64),
        seed: u64,
    ) -> Result<Marks, GenerateError> {
        let pose = |world: &World, (x, y): (i64, i64)| {
            let [px, py] = world.cell_centre_m(x, y);
            Pose2::new(round_mm(px), round_mm(py), 0.0)
        };
        let home_pose = pose(&self.world, home);
        if !reach.is_reachable_m(home_pose.x_m, home_pose.y_m) {
            return Err(GenerateError::NoRoom("home", seed));
        }
        let mut docks = Vec::new();
        let step = self.c(2.5 * self.p.robot_radius_m);
        for k in 1..=self.p.docks as i64 {
            for cand in [
                (home.0, home.1 + k * step),
                (home.0, home.1 - k * step),
                (home.0 + k * step, home.1),
            ] {
                let p = pose(&self.world, cand);
                if reach.is_reachable_m(p.x_m, p.y_m) && !docks.contains(&p) {
                    docks.push(p);
                    break;
                }
            }
        }
        let mut taken = vec![home];
        let mut objects = Vec::new();
        let kinds = std::iter::repeat_n(ObjectKind::Victim, self.p.victims)
            .chain(std::iter::repeat_n(ObjectKind::Hazard, self.p.hazards));
        for (id, kind) in (1u32..).zip(kinds) {
            let cell = self
                .reachable_cell(reach, home, 3.0, 2.0, &taken)
                .ok_or(GenerateError::NoRoom("an object of interest", seed))?;
            taken.push(cell);
            let p = pose(&self.world, cell);
            let (radius_m, height_m) = match kind {
                ObjectKind::Victim => (0.25, 0.3),
                ObjectKind::Hazard => (0.15, 0.5),
            };
            objects.push(ObjectOfInterest {
                id,
                kind,
                x_m: p.x_m,
                y_m: p.y_m,
                radius_m,
                height_m,
            });
        }
        const LABELS: [&str; 4] = ["unstable ceiling", "fire", "gas leak", "flooded floor"];
        let mut danger_zones = Vec::new();
        let mut zone_cells = Vec::new();
        for _ in 0..self.p.danger_zones {
            let Some((x, y)) = self.reachable_cell(reach, home, 4.0, 4.0, &zone_cells) else {
                break;
            };
            zone_cells.push((x, y));
            let [cx, cy] = self.world.cell_centre_m(x, y);
            let hw = f64::from(self.rng.random_range(8u32..=20)) / 10.0;
            let hh = f64::from(self.rng.random_range(8u32..=20)) / 10.0;
            let label = LABELS[self.rng.random_range(0..LABELS.len())].to_owned();
            danger_zones.push(DangerZone {
                label,
                min_x_m: round_mm(cx - hw / 2.0),
                min_y_m: round_mm(cy - hh / 2.0),
                max_x_m: round_mm(cx + hw / 2.0),
                max_y_m: round_mm(cy + hh / 2.0),
            });
        }
        Ok(Marks {
            home: home_pose,
            starts: Vec::new(),
            docks,
            objects,
            danger_zones,
        })
    }
}
