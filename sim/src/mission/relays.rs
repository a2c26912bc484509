//! Relays in the lockstep mission (origin paper, Eq. 1).
//!
//! - Breadcrumbs ([`Breadcrumbs`]): the robot that carries relays (robot-1) runs the
//!   [`BreadcrumbPolicy`] every tick with the radio model as its link model
//!   ([`RadioLink`]: log-distance path loss plus the walls of the site along the ray, no
//!   fading): the predicted link is the best one from its position (and from the next
//!   [`RelayOptions::lookahead_m`] of its planned path) to a mesh node that is connected
//!   to the console without going through the carrier itself (the console, standing and
//!   dropped relays). When the policy fires, the next carried relay `relay-N` is dropped
//!   at the robot's position: its slot in the simulated mesh, there from the start but
//!   inactive, becomes a live router from this tick on, with links from the radio model
//!   like every node's.
//! - Plan ([`relays_report`]): after the mission, `plan_relays` on the explored map (every
//!   robot's map placed in the world, the report's `world-map`) with the console as base
//!   and the standing relays as existing ones proposes [`RelayOptions::plan_count`]
//!   positions; the report gives the share of the explored free area with a usable link
//!   to the console for the standing relays alone, with the relays actually dropped, and
//!   with the proposed ones.

use std::collections::{BTreeMap, VecDeque};

use meshslam_slam::explore::{
    BreadcrumbDecision, BreadcrumbOptions, BreadcrumbPolicy, CellClass, Costmap, CostmapOptions,
    LinkModel, NavGrid, RelayPlanOptions, plan_relays,
};
use meshslam_slam::grid::CellIndex;
use serde::Serialize;

use super::engine::{Engine, SimRobot};
use super::net::SimNet;
use crate::output::map::MapRaster;
use crate::radio::{RadioConfig, RadioEnvironment, link_budget};

/// How relays are carried, dropped and planned.
#[derive(Debug, Clone, PartialEq)]
pub struct RelayOptions {
    /// Relays robot-1 carries (and may drop); 0 = none.
    pub carried: u32,
    /// Standing relays, at the site's docks in turn (home when it has none).
    pub standing: usize,
    pub breadcrumb: BreadcrumbOptions,
    /// How far along its planned path the carrier predicts its link.
    pub lookahead_m: f64,
    /// Relay positions the planner proposes after the mission.
    pub plan_count: usize,
    pub plan: RelayPlanOptions,
}

impl Default for RelayOptions {
    fn default() -> Self {
        Self {
            carried: 2,
            standing: 1,
            breadcrumb: BreadcrumbOptions::default(),
            lookahead_m: 1.5,
            plan_count: 2,
            plan: RelayPlanOptions {
                max_link_evaluations: 1_000_000,
                ..RelayPlanOptions::default()
            },
        }
    }
}

/// The radio model's predicted RSSI between two points of the site (no fading).
pub struct RadioLink<'a> {
    pub config: &'a RadioConfig,
    pub env: &'a dyn RadioEnvironment,
}

impl std::fmt::Debug for RadioLink<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RadioLink")
            .field("config", self.config)
            .finish_non_exhaustive()
    }
}

impl LinkModel for RadioLink<'_> {
    fn predicted_rssi_dbm(&self, a_m: (f64, f64), b_m: (f64, f64)) -> f64 {
        let (a, b) = ([a_m.0, a_m.1], [b_m.0, b_m.1]);
        let d = (a[0] - b[0]).hypot(a[1] - b[1]);
        link_budget(self.config, d, self.env.walls_crossed(a, b))
    }
}

/// One relay dropped during the mission.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RelayDrop {
    /// Its mesh name (`relay-N`).
    pub name: String,
    /// The robot that dropped it.
    pub by: String,
    pub at_s: f64,
    pub position_m: [f64; 2],
    /// The predicted link to the mesh that made the policy drop it (dBm).
    pub predicted_rssi_dbm: f64,
}

/// The breadcrumb state of the carrier (see the module docs).
#[derive(Debug)]
pub struct Breadcrumbs {
    carrier: usize,
    policy: BreadcrumbPolicy,
    /// Mesh node index of each carried relay, in drop order.
    slots: Vec<usize>,
    lookahead_m: f64,
    drops: Vec<RelayDrop>,
}

impl Breadcrumbs {
    /// `carrier`: the robot (and mesh node) index; `slots`: the mesh nodes of the relays
    /// it carries, which the caller creates inactive.
    ///
    /// # Errors
    /// Invalid breadcrumb options.
    pub fn new(options: &RelayOptions, carrier: usize, slots: Vec<usize>) -> anyhow::Result<Self> {
        let count = u32::try_from(slots.len())?;
        anyhow::ensure!(
            options.lookahead_m.is_finite() && options.lookahead_m >= 0.0,
            "relay lookahead_m must be >= 0"
        );
        Ok(Self {
            carrier,
            policy: BreadcrumbPolicy::new(&options.breadcrumb, count)
                .map_err(|e| anyhow::anyhow!("breadcrumb options: {e}"))?,
            slots,
            lookahead_m: options.lookahead_m,
            drops: Vec::new(),
        })
    }

    pub fn carrier(&self) -> usize {
        self.carrier
    }

    pub fn slots(&self) -> &[usize] {
        &self.slots
    }

    pub fn drops(&self) -> &[RelayDrop] {
        &self.drops
    }

    pub fn relays_left(&self) -> u32 {
        self.policy.relays_left()
    }

    /// Where each carried relay is: where it was dropped, or on the carrier.
    pub fn slot_positions_m(&self, carrier_m: [f64; 2]) -> Vec<[f64; 2]> {
        (0..self.slots.len())
            .map(|k| self.drops.get(k).map_or(carrier_m, |d| d.position_m))
            .collect()
    }

    /// One tick: the policy on the carrier's position, with the mesh as the last radio
    /// tick left it; a drop activates the next slot in `net` (live from this tick's radio
    /// update on). `positions_m` are every mesh node's positions this tick.
    pub fn tick(
        &mut self,
        now_ns: u64,
        carrier: &Carrier,
        positions_m: &[[f64; 2]],
        console: usize,
        net: &mut SimNet,
        link: &RadioLink<'_>,
    ) -> Option<RelayDrop> {
        if net.options().mesh_disabled || self.policy.relays_left() == 0 {
            return None;
        }
        let robot_m = (carrier.position_m[0], carrier.position_m[1]);
        let ahead = path_ahead(&carrier.path_m, robot_m, self.lookahead_m);
        let connected = connected_without(net, console, self.carrier);
        let at = |i: usize| positions_m.get(i).map(|p| (p[0], p[1]));
        let best_at = |p: (f64, f64)| {
            connected
                .iter()
                .filter_map(|&i| at(i))
                .map(|n| link.predicted_rssi_dbm(n, p))
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let current = best_at(robot_m);
        let predicted = ahead.iter().map(|&p| best_at(p)).fold(current, f64::min);
        // Spacing: from every relay in place and the console, connected or not.
        let nearest = std::iter::once(console)
            .chain(
                (0..net.nodes().len())
                    .filter(|&i| i != self.carrier && net.nodes()[i].router && net.is_active(i)),
            )
            .filter_map(at)
            .map(|n| (n.0 - robot_m.0).hypot(n.1 - robot_m.1))
            .fold(f64::INFINITY, f64::min);
        let decision = self
            .policy
            .update_with_rssi(robot_m, current, predicted, nearest);
        let BreadcrumbDecision::Drop { at_m } = decision else {
            return None;
        };
        let slot = *self.slots.get(self.drops.len())?;
        net.set_active(slot, true);
        let drop = RelayDrop {
            name: net.nodes()[slot].name.clone(),
            by: carrier.name.clone(),
            at_s: now_ns as f64 * 1e-9,
            position_m: [at_m.0, at_m.1],
            predicted_rssi_dbm: predicted,
        };
        tracing::debug!(relay = %drop.name, x_m = at_m.0, y_m = at_m.1, "relay dropped");
        self.drops.push(drop.clone());
        Some(drop)
    }
}

/// What the policy knows of the carrier at one tick (world frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Carrier {
    pub name: String,
    pub position_m: [f64; 2],
    /// Its planned path, if any.
    pub path_m: Vec<(f64, f64)>,
}

impl Carrier {
    /// The simulated robot's view; `None` when its agent is dead (it decides nothing).
    pub fn of(robot: &SimRobot) -> Option<Self> {
        let node = robot.node.as_ref()?;
        let pose = robot.drive.pose();
        // The local frame starts at the robot's true start pose.
        let path_m = node
            .autonomy()
            .path_m()
            .map(|p| {
                p.iter()
                    .map(|&(x, y)| robot.start.transform_point(x, y))
                    .collect()
            })
            .unwrap_or_default();
        Some(Self {
            name: robot.name.clone(),
            position_m: [pose.x_m, pose.y_m],
            path_m,
        })
    }
}

/// The points of `path_m` from the one nearest `robot_m` on, up to `lookahead_m` of path.
pub fn path_ahead(path_m: &[(f64, f64)], robot_m: (f64, f64), lookahead_m: f64) -> Vec<(f64, f64)> {
    let dist = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1);
    let Some(start) = path_m
        .iter()
        .enumerate()
        .min_by(|a, b| dist(*a.1, robot_m).total_cmp(&dist(*b.1, robot_m)))
        .map(|(i, _)| i)
    else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut travelled = 0.0;
    let mut last = robot_m;
    for &p in &path_m[start..] {
        travelled += dist(last, p);
        if travelled > lookahead_m {
            break;
        }
        out.push(p);
        last = p;
    }
    out
}

/// Routers (and the console) connected to the console by up links whose intermediate
/// nodes are routers other than `without`; `without` itself is left out.
pub fn connected_without(net: &SimNet, console: usize, without: usize) -> Vec<usize> {
    let Some(links) = net.links() else {
        return Vec::new();
    };
    let n = links.node_count();
    let nodes = net.nodes();
    let mut seen = vec![false; n];
    let mut out = Vec::new();
    let mut queue = VecDeque::new();
    if console < n {
        seen[console] = true;
        queue.push_back(console);
    }
    while let Some(u) = queue.pop_front() {
        out.push(u);
        let next: Vec<usize> = (0..n)
            .filter(|&v| {
                !seen[v]
                    && v != without
                    && links.get(u, v).is_some_and(|l| l.up)
                    && nodes.get(v).is_some_and(|x| x.router)
            })
            .collect();
        for v in next {
            seen[v] = true;
            queue.push_back(v);
        }
    }
    out.sort_unstable();
    out
}

/// The planner's proposal on the explored map, and what it is worth.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RelayPlanReport {
    /// Proposed positions, in the order chosen, and the node each links to
    /// (`console-0`, a standing relay, or an earlier proposed one `proposed-K`).
    pub proposed_m: Vec<[f64; 2]>,
    pub uplinks: Vec<String>,
    /// Share of the explored free area (sampled) with a usable link to the console:
    /// standing relays only, with the relays actually dropped, with the proposed ones.
    pub covered_standing: f64,
    pub covered_with_drops: f64,
    pub covered_with_proposed: f64,
    pub samples: usize,
    pub sample_spacing_m: f64,
    pub min_rssi_dbm: f64,
}

/// Relays in the report: what stood, what was dropped, who forwarded, and the plan.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RelaysReport {
    pub standing_m: Vec<[f64; 2]>,
    pub carrier: Option<String>,
    pub carried: u32,
    pub drops: Vec<RelayDrop>,
    /// Deliveries each router forwarded as an intermediate hop, by mesh name.
    pub forwarded: BTreeMap<String, u64>,
    pub plan: Option<RelayPlanReport>,
}

/// The explored map as a planning grid: free at p ≤ 0.41, occupied at p ≥ 0.6 (the
/// agent's classification thresholds), unknown otherwise.
fn navgrid_of(map: &MapRaster) -> anyhow::Result<NavGrid> {
    let res = map.resolution_m;
    #[allow(clippy::cast_possible_truncation)]
    let origin = CellIndex::new(
        (map.origin_x_m / res).round() as i32,
        (map.origin_y_m / res).round() as i32,
    );
    let mut nav = NavGrid::new(res, origin, map.width, map.height)
        .map_err(|e| anyhow::anyhow!("explored grid: {e}"))?;
    for (i, p) in map.probability.iter().enumerate() {
        let class = match p {
            Some(p) if *p <= 0.41 => CellClass::Free,
            Some(p) if *p >= 0.6 => CellClass::Occupied,
            _ => continue,
        };
        #[allow(clippy::cast_possible_truncation, clippy::cast_possible_wrap)]
        let cell = CellIndex::new(
            origin.x + (i % map.width) as i32,
            origin.y + (i / map.width) as i32,
        );
        nav.set(cell, class);
    }
    Ok(nav)
}

/// The relays section of the report; `explored` is the world-frame union of the maps.
///
/// # Errors
/// The planner's options are invalid.
pub fn relays_report(engine: &Engine, explored: &MapRaster) -> anyhow::Result<RelaysReport> {
    let names: Vec<&str> = engine.net.nodes().iter().map(|n| n.name.as_str()).collect();
    let forwarded = engine
        .net
        .forwarded()
        .iter()
        .zip(&names)
        .filter(|(f, _)| **f > 0)
        .map(|(f, n)| ((*n).to_owned(), *f))
        .collect();
    let drops = engine
        .breadcrumbs
        .as_ref()
        .map(|b| b.drops().to_vec())
        .unwrap_or_default();
    let options = &engine.config.relays;
    let plan = if engine.config.net.mesh_disabled {
        None
    } else {
        Some(plan_on(engine, explored, &drops, options)?)
    };
    Ok(RelaysReport {
        standing_m: engine.relays_m.clone(),
        carrier: engine
            .breadcrumbs
            .as_ref()
            .and_then(|b| engine.robots.get(b.carrier()))
            .map(|r| r.name.clone()),
        carried: engine
            .breadcrumbs
            .as_ref()
            .map_or(0, |b| u32::try_from(b.slots().len()).unwrap_or(u32::MAX)),
        drops,
        forwarded,
        plan,
    })
}

fn plan_on(
    engine: &Engine,
    explored: &MapRaster,
    drops: &[RelayDrop],
    options: &RelayOptions,
) -> anyhow::Result<RelayPlanReport> {
    let costmap = Costmap::new(
        navgrid_of(explored)?,
        &CostmapOptions {
            robot_radius_m: engine.config.drive.radius_m,
            inflation_radius_m: engine.config.drive.radius_m.max(0.6),
            ..CostmapOptions::default()
        },
    )
    .map_err(|e| anyhow::anyhow!("explored costmap: {e}"))?;
    let link = RadioLink {
        config: &engine.config.radio,
        env: &engine.site.world,
    };
    let base = (engine.console_m[0], engine.console_m[1]);
    let standing: Vec<(f64, f64)> = engine.relays_m.iter().map(|p| (p[0], p[1])).collect();
    let mut with_drops = standing.clone();
    with_drops.extend(drops.iter().map(|d| (d.position_m[0], d.position_m[1])));
    let err = |e| anyhow::anyhow!("relay plan: {e}");
    let actual = plan_relays(&costmap, base, &with_drops, 0, &link, &options.plan).map_err(err)?;
    let plan = plan_relays(
        &costmap,
        base,
        &standing,
        options.plan_count,
        &link,
        &options.plan,
    )
    .map_err(err)?;
    let standing_names: Vec<String> = (1..=standing.len()).map(|k| format!("relay-{k}")).collect();
    let uplinks = plan
        .uplink
        .iter()
        .map(|&u| match u {
            0 => "console-0".to_owned(),
            u if u <= standing.len() => standing_names[u - 1].clone(),
            u => format!("proposed-{}", u - standing.len()),
        })
        .collect();
    Ok(RelayPlanReport {
        proposed_m: plan.relays_m.iter().map(|p| [p.0, p.1]).collect(),
        uplinks,
        covered_standing: plan.covered_before,
        covered_with_drops: actual.covered_before,
        covered_with_proposed: plan.covered_after,
        samples: plan.samples,
        sample_spacing_m: plan.sample_spacing_m,
        min_rssi_dbm: options.plan.min_rssi_dbm,
    })
}
