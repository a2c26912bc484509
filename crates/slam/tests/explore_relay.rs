//! Relay deployment on a U-shaped corridor (72 m of corridor inside solid walls, so radio
//! only travels along it): the planner connects the whole explored corridor to the base,
//! and a robot driving the corridor with the breadcrumb policy never loses the mesh.

use crate::explore_world::{RES_M, world};
use meshslam_slam::explore::{
    BreadcrumbDecision, BreadcrumbOptions, BreadcrumbPolicy, CellClass, Costmap, CostmapOptions,
    NavGrid, RelayPlanOptions, plan_relays,
};
use meshslam_slam::grid::{CellIndex, for_each_ray_cell};

/// 30 × 20 m of solid wall with a 2 m wide U corridor: bottom y ∈ (1, 3), right x ∈ (27,
/// 29), top y ∈ (17, 19).
fn corridor() -> NavGrid {
    let mut nav = world(30.0, 20.0, &[(0.0, 0.0, 30.0, 20.0)]);
    for i in 0..nav.len() {
        let c = nav.cell_at(i);
        let (x, y) = nav.cell_center_m(c);
        let inside = |x0: f64, y0: f64, x1: f64, y1: f64| x > x0 && x < x1 && y > y0 && y < y1;
        if inside(1.0, 1.0, 29.0, 3.0)
            || inside(27.0, 1.0, 29.0, 19.0)
            || inside(1.0, 17.0, 29.0, 19.0)
        {
            nav.set(c, CellClass::Free);
        }
    }
    nav
}

/// −40 dBm at 1 m, exponent 2.5, 3 dB per wall cell (0.1 m) crossed.
fn link(truth: &NavGrid, a: (f64, f64), b: (f64, f64)) -> f64 {
    let d = (a.0 - b.0).hypot(a.1 - b.1).max(0.5);
    let mut wall_cells = 0;
    for_each_ray_cell(
        a.0 / RES_M,
        a.1 / RES_M,
        b.0 / RES_M,
        b.1 / RES_M,
        true,
        |x, y| {
            if truth.class(CellIndex::new(x, y)) == CellClass::Occupied {
                wall_cells += 1;
            }
        },
    );
    -40.0 - 25.0 * d.log10() - 3.0 * f64::from(wall_cells)
}

#[test]
fn relay_plan_connects_the_whole_corridor() {
    let truth = corridor();
    let cm = Costmap::new(truth.clone(), &CostmapOptions::default()).unwrap();
    let model = |a: (f64, f64), b: (f64, f64)| link(&truth, a, b);
    let opts = RelayPlanOptions {
        min_rssi_dbm: -75.0,
        ..RelayPlanOptions::default()
    };
    let base = (2.0, 2.0);
    let none = plan_relays(&cm, base, &[], 0, &model, &opts).unwrap();
    assert!(none.relays_m.is_empty());
    assert!(none.covered_before < 0.5, "{}", none.covered_before);
    assert_eq!(none.covered_before, none.covered_after);
    let one = plan_relays(&cm, base, &[], 1, &model, &opts).unwrap();
    let plan = plan_relays(&cm, base, &[], 4, &model, &opts).unwrap();
    println!("relay plan: {plan:?}");
    assert!(one.covered_after > one.covered_before);
    assert!(plan.covered_after > one.covered_after);
    assert!(
        plan.covered_after >= 0.999,
        "covered {}",
        plan.covered_after
    );
    assert!(plan.samples > 50);
    // Every relay stands on a traversable cell and links to the node it names.
    let mut nodes = vec![base];
    for (k, &p) in plan.relays_m.iter().enumerate() {
        assert!(
            cm.traversable(cm.nav().cell_of(p.0, p.1)),
            "relay {k} at {p:?}"
        );
        let up = nodes[plan.uplink[k]];
        assert!(
            model(up, p) >= -75.0,
            "relay {k} at {p:?} not linked to {up:?}"
        );
        nodes.push(p);
    }
    // A standing relay near the first corner (23 m from the base, linked to it): it
    // already covers more, and no more new relays are needed than without it.
    let standing = plan_relays(&cm, base, &[(25.0, 2.0)], 4, &model, &opts).unwrap();
    assert!(standing.covered_before > none.covered_before);
    assert!(standing.relays_m.len() <= plan.relays_m.len());
    assert!(standing.covered_after >= 0.999);
}

#[test]
fn breadcrumbs_keep_a_robot_connected_along_the_corridor() {
    let truth = corridor();
    let model = |a: (f64, f64), b: (f64, f64)| link(&truth, a, b);
    let opts = BreadcrumbOptions::default();
    let mut policy = BreadcrumbPolicy::new(&opts, 4).unwrap();
    let base = (2.0, 2.0);
    // Drive the centre line of the U at 10 cm steps.
    let mut route = Vec::new();
    let mut x = 2.0;
    while x < 28.0 {
        route.push((x, 2.0));
        x += 0.1;
    }
    let mut y = 2.0;
    while y < 18.0 {
        route.push((28.0, y));
        y += 0.1;
    }
    let mut x = 28.0;
    while x > 2.0 {
        route.push((x, 18.0));
        x -= 0.1;
    }
    let mut worst = f64::INFINITY;
    for (k, &p) in route.iter().enumerate() {
        // The next 1.5 m of the route.
        let ahead = &route[(k + 1).min(route.len())..(k + 16).min(route.len())];
        if let BreadcrumbDecision::Drop { at_m } = policy.update(p, ahead, &[base], &model) {
            assert_eq!(at_m, p);
        }
        let best = std::iter::once(&base)
            .chain(policy.dropped_m())
            .map(|&n| model(n, p))
            .fold(f64::NEG_INFINITY, f64::max);
        worst = worst.min(best);
    }
    let drops = policy.dropped_m().to_vec();
    println!("breadcrumbs: {drops:?}, worst link {worst:.1} dBm");
    assert!(drops.len() >= 2 && drops.len() <= 4, "{drops:?}");
    assert!(worst >= opts.lost_below_dbm, "lost the mesh: {worst} dBm");
    // The relays form a chain: each one links to the base or an earlier relay.
    for (k, &d) in drops.iter().enumerate() {
        let best = std::iter::once(&base)
            .chain(&drops[..k])
            .map(|&n| model(n, d))
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(
            best >= opts.drop_below_dbm - 3.0,
            "relay {k} at {d:?}: {best} dBm"
        );
    }
}
