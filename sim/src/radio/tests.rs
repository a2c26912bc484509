#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use meshslam_wire::{Message, NodeId, RobotId};

use super::*;

/// Distance at which the default config gives `rssi_dbm` with no walls (inverse budget).
fn distance_for(config: &RadioConfig, rssi_dbm: f64) -> f64 {
    let excess_db = config.tx_power_dbm - config.reference_loss_db - rssi_dbm;
    10f64.powf(excess_db / (10.0 * config.path_loss_exponent))
}

#[test]
fn path_loss_matches_hand_computation() {
    let c = RadioConfig::default();
    // 15 dBm - (40 + 27 log10(10) + 2 * 6) = -64 dBm.
    assert!((link_budget(&c, 10.0, 2) - (-64.0)).abs() < 1e-9);
    // Below the reference distance the reference loss applies: 15 - 40.
    assert!((link_budget(&c, 0.2, 0) - (-25.0)).abs() < 1e-9);
    // 100 m, no walls: 15 - (40 + 54) = -79.
    assert!((link_budget(&c, 100.0, 0) - (-79.0)).abs() < 1e-9);
}

#[test]
fn link_quality_from_rssi() {
    let c = RadioConfig::default();
    let walls = WallSegments::new(vec![[[5.0, -1.0], [5.0, 1.0]], [[7.0, -1.0], [7.0, 1.0]]]);
    let mut model = RadioModel::new(c.clone(), 1).unwrap();
    let table = model.tick(&walls, &[[0.0, 0.0], [10.0, 0.0]]).unwrap();
    let l = table.get(0, 1).unwrap();
    assert_eq!(l.walls, 2);
    assert!((l.rssi_dbm + 64.0).abs() < 1e-9);
    assert!(l.up);
    // -64 dBm is above the 54 Mbit/s step (-65): 54000 * 0.5 kbit/s.
    assert!((l.rate_kbps - 27_000.0).abs() < 1e-9);
    // 2 ms processing + 1500 B * 8 / 27000 kbit/s.
    assert!((l.latency_ms - (2.0 + 12_000.0 / 27_000.0)).abs() < 1e-9);
    assert!(l.loss < 1e-6, "loss {}", l.loss);
    assert_eq!(table.get(1, 0), Some(l));
    assert_eq!(table.get(0, 0), None);
}

#[test]
fn loss_curve_and_rate_table() {
    let c = RadioConfig::default();
    assert!((loss_from_margin(&c, 0.0) - 0.1).abs() < 1e-12);
    assert!(loss_from_margin(&c, -5.0) > 0.9);
    assert!(loss_from_margin(&c, 6.0) < 0.001);
    let mut prev = 1.0;
    for m in -10..20 {
        let p = loss_from_margin(&c, f64::from(m));
        assert!(p < prev, "loss must fall as the margin grows");
        prev = p;
    }
    let t = c.sorted_rate_table();
    assert_eq!(rate_for_rssi(&t, -50.0), 54_000.0);
    assert_eq!(rate_for_rssi(&t, -75.0), 18_000.0);
    assert_eq!(rate_for_rssi(&t, -82.0), 6_000.0);
    // Inside the hysteresis band below sensitivity: the lowest rate.
    assert_eq!(rate_for_rssi(&t, -83.0), 6_000.0);
}

#[test]
fn hysteresis_keeps_an_edge_link_from_flapping() {
    let c = RadioConfig::default();
    let band = distance_for(&c, -80.5); // between down (-82) and up (-79)
    let strong = distance_for(&c, -70.0);
    let weak = distance_for(&c, -83.0);
    let mut model = RadioModel::new(c, 7).unwrap();
    let mut up_at = |d: f64| {
        model
            .tick(&OpenSpace, &[[0.0, 0.0], [d, 0.0]])
            .unwrap()
            .get(0, 1)
            .unwrap()
            .up
    };
    assert!(!up_at(band), "a new link in the band starts down");
    assert!(up_at(strong));
    assert!(up_at(band), "an up link stays up in the band");
    assert!(!up_at(weak));
    assert!(!up_at(band), "a down link stays down in the band");
    assert!(up_at(strong));
}

#[test]
fn down_link_carries_nothing() {
    let c = RadioConfig::default();
    let far = distance_for(&c, -95.0);
    let mut model = RadioModel::new(c, 0).unwrap();
    let l = *model
        .tick(&OpenSpace, &[[0.0, 0.0], [far, 0.0]])
        .unwrap()
        .get(0, 1)
        .unwrap();
    assert!(!l.up);
    assert_eq!(l.loss, 1.0);
    assert_eq!(l.rate_kbps, 0.0);
}

fn ring(n: usize) -> Vec<[f64; 2]> {
    (0..n)
        .map(|i| {
            let a = i as f64 * 0.7;
            [30.0 * a.cos(), 30.0 * a.sin() + i as f64]
        })
        .collect()
}

#[test]
fn shadow_fading_is_seeded() {
    let c = RadioConfig {
        shadow_sigma_db: 4.0,
        ..RadioConfig::default()
    };
    let nodes = ring(12);
    let run = |seed| {
        let mut m = RadioModel::new(c.clone(), seed).unwrap();
        (0..5)
            .map(|_| m.tick(&OpenSpace, &nodes).unwrap().clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
    // Fading around the budget has roughly the configured spread.
    let mut m = RadioModel::new(c.clone(), 9).unwrap();
    let mut sq = 0.0;
    let mut count = 0.0;
    for _ in 0..50 {
        for (a, b, l) in m.tick(&OpenSpace, &nodes).unwrap().pairs() {
            let d = l.distance_m;
            let _ = (a, b);
            let e = l.rssi_dbm - link_budget(&c, d, 0);
            sq += e * e;
            count += 1.0;
        }
    }
    let sd = (sq / count).sqrt();
    assert!((sd - 4.0).abs() < 0.6, "shadow sd {sd}");
}

#[test]
fn nodes_can_be_appended() {
    let mut m = RadioModel::new(RadioConfig::default(), 0).unwrap();
    let before = m
        .tick(&OpenSpace, &[[0.0, 0.0], [5.0, 0.0]])
        .unwrap()
        .clone();
    let after = m
        .tick(&OpenSpace, &[[0.0, 0.0], [5.0, 0.0], [0.0, 8.0]])
        .unwrap();
    assert_eq!(after.node_count(), 3);
    assert_eq!(after.get(0, 1), before.get(0, 1));
    assert!((after.get(2, 1).unwrap().distance_m - 89f64.sqrt()).abs() < 1e-9);
    assert_eq!(after.pairs().count(), 3);
}

#[test]
fn bad_inputs_are_named() {
    let mut m = RadioModel::new(RadioConfig::default(), 0).unwrap();
    let e = m
        .tick(&OpenSpace, &[[0.0, 0.0], [f64::NAN, 1.0]])
        .unwrap_err();
    assert!(e.to_string().contains("node 1"), "{e}");
    let e = RadioConfig::from_toml("wall_loss_db = -3.0").unwrap_err();
    assert!(e.to_string().contains("wall_loss_db"), "{e}");
    let e = RadioConfig::from_toml("wall_los_db = 3.0").unwrap_err();
    assert!(e.to_string().contains("wall_los_db"), "{e}");
    let c = RadioConfig::from_toml("wall_loss_db = 10.0\npath_loss_exponent = 3.0").unwrap();
    assert_eq!(c.wall_loss_db, 10.0);
    assert_eq!(c.sensitivity_dbm, -82.0);
}

/// Builds a table from explicit up/down flags on a line of nodes spaced 1 m apart.
fn table_with(n: usize, up_pairs: &[(usize, usize)]) -> LinkTable {
    let mut m = RadioModel::new(RadioConfig::default(), 0).unwrap();
    let positions: Vec<[f64; 2]> = (0..n).map(|i| [i as f64, 0.0]).collect();
    let mut t = m.tick(&OpenSpace, &positions).unwrap().clone();
    for a in 0..n {
        for b in a + 1..n {
            if !up_pairs.contains(&(a, b)) {
                let l = t.get_mut(a, b).unwrap();
                *l = l.cut();
            }
        }
    }
    t
}

#[test]
fn peers_do_not_relay_routers_do() {
    // robot 0 - node 1 - robot 2, and 3 alone.
    let t = table_with(4, &[(0, 1), (1, 2)]);
    let peer = Topology::new(&t, &[false, false, false, false]).unwrap();
    assert!(peer.reachable(0, 1) && peer.reachable(1, 2));
    assert!(!peer.reachable(0, 2));
    let router = Topology::new(&t, &[false, true, false, false]).unwrap();
    assert!(router.reachable(0, 2));
    assert!(!router.reachable(0, 3));
    assert_eq!(router.partitions(), vec![vec![0, 1, 2], vec![3]]);
    let r = router.route(&t, 0, 2).unwrap();
    assert_eq!(r.nodes, vec![0, 1, 2]);
    let hop = t.get(0, 1).unwrap().latency_ms;
    assert!((r.latency_ms - 2.0 * hop).abs() < 1e-9);
    assert!(peer.route(&t, 0, 2).is_none());
    let e = Topology::new(&t, &[false]).unwrap_err();
    assert!(e.to_string().contains("is_router"), "{e}");
}

#[test]
fn routes_prefer_lower_latency_and_chain_through_routers() {
    // 0 - 1 - 2 - 3 with routers 1 and 2, plus a cut node 3 later.
    let mut t = table_with(4, &[(0, 1), (1, 2), (2, 3)]);
    let topo = Topology::new(&t, &[false, true, true, false]).unwrap();
    assert_eq!(topo.route(&t, 0, 3).unwrap().nodes, vec![0, 1, 2, 3]);
    t.cut_node(2);
    let topo = Topology::new(&t, &[false, true, true, false]).unwrap();
    assert_eq!(topo.partitions(), vec![vec![0, 1], vec![2], vec![3]]);
}

#[test]
fn wire_conversion_validates() {
    let mut m = RadioModel::new(RadioConfig::default(), 0).unwrap();
    let t = m.tick(&OpenSpace, &[[0.0, 0.0], [20.0, 0.0]]).unwrap();
    let l = t.get(0, 1).unwrap();
    let q = to_link_quality(NodeId::Robot(RobotId(1)), NodeId::Relay(0), l);
    q.validate().unwrap();
    assert_eq!(q.up, l.up);
    assert!((f64::from(q.rssi_dbm) - l.rssi_dbm).abs() < 1e-3);
    let cut = to_link_quality(NodeId::Robot(RobotId(1)), NodeId::Relay(0), &l.cut());
    cut.validate().unwrap();
    assert!(!cut.up && cut.loss == 1.0);
}
