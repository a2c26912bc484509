//! Relays in the lockstep mission: breadcrumb drops that become live routers, the planner
//! after the mission, and the same mission with the mesh disabled.

use meshslam_agent::node::{Outbound, TrafficClass};
use meshslam_sim::mission::engine::{Engine, node_names};
use meshslam_sim::mission::net::{NetNode, NetOptions, SimNet};
use meshslam_sim::mission::relays::{Breadcrumbs, Carrier, RadioLink, RelayOptions};
use meshslam_sim::mission::report::{MissionReport, build};
use meshslam_sim::mission::{MissionArgs, engine_config, simulate};
use meshslam_sim::radio::{OpenSpace, RadioConfig};
use meshslam_sim::scenario::ScenarioState;
use meshslam_sim::world::generate::{WorldKind, generate};
use meshslam_slam::explore::LinkModel;
use zenoh::key_expr::OwnedKeyExpr;

const POSE_KEY: &str = "meshslam/sim/robot/2/pose";

/// A line of nodes in open space: robot-1 (the carrier, a router), robot-2 standing
/// far out at 200 m (a plain peer), two carried relay slots, the console at 0 m.
fn line_mesh(carried: usize) -> (SimNet, Option<Breadcrumbs>) {
    let mut nodes = vec![
        NetNode {
            name: "robot-1".into(),
            router: true,
            subscriptions: Vec::new(),
        },
        NetNode {
            name: "robot-2".into(),
            router: false,
            subscriptions: Vec::new(),
        },
    ];
    for k in 0..carried {
        nodes.push(NetNode {
            name: format!("relay-{}", k + 1),
            router: true,
            subscriptions: Vec::new(),
        });
    }
    nodes.push(NetNode {
        name: "console-0".into(),
        router: false,
        subscriptions: vec![
            OwnedKeyExpr::autocanonize(String::from("meshslam/sim/robot/*/pose")).unwrap(),
        ],
    });
    let mut net = SimNet::new(nodes, RadioConfig::default(), NetOptions::default(), 5).unwrap();
    let slots: Vec<usize> = (2..2 + carried).collect();
    for &s in &slots {
        net.set_active(s, false);
    }
    let crumbs = (carried > 0).then(|| {
        Breadcrumbs::new(
            &RelayOptions {
                carried: carried as u32,
                ..RelayOptions::default()
            },
            0,
            slots,
        )
        .unwrap()
    });
    (net, crumbs)
}

/// The carrier drives from the console out to 200 m and back; robot-2 publishes a pose
/// at the end. Returns the drops and whether the pose reached the console.
fn drive_out_and_back(carried: usize) -> (Vec<[f64; 2]>, bool, SimNet) {
    let (mut net, mut crumbs) = line_mesh(carried);
    let radio = RadioConfig::default();
    let link = RadioLink {
        config: &radio,
        env: &OpenSpace,
    };
    let console = 2 + carried;
    let state = ScenarioState::new(console + 1);
    let far_m = [200.0, 0.0];
    let tick_ns = 50_000_000;
    // 0.5 m a tick out to 200 m, then back to the console.
    let xs: Vec<f64> = (0..=400)
        .chain((0..=400).rev())
        .map(|k| f64::from(k) * 0.5)
        .collect();
    let mut now_ns = 0;
    for &x in &xs {
        let carrier_m = [x, 0.0];
        let mut positions = vec![carrier_m, far_m];
        if let Some(c) = &crumbs {
            positions.extend(c.slot_positions_m(carrier_m));
        }
        positions.push([0.0, 0.0]);
        if let Some(c) = crumbs.as_mut() {
            let carrier = Carrier {
                name: "robot-1".into(),
                position_m: carrier_m,
                path_m: vec![(x + 0.5, 0.0), (x + 1.0, 0.0)],
            };
            c.tick(now_ns, &carrier, &positions, console, &mut net, &link);
        }
        net.update(now_ns, &OpenSpace, &positions, &state).unwrap();
        now_ns += tick_ns;
    }
    net.publish(
        now_ns,
        1,
        &Outbound {
            key: POSE_KEY.into(),
            bytes: vec![7; 100],
            class: TrafficClass::Pose,
        },
    );
    let heard = net
        .due(now_ns + 10_000_000_000)
        .iter()
        .any(|d| d.to == console && d.from == 1);
    let drops = crumbs
        .map(|c| c.drops().iter().map(|d| d.position_m).collect())
        .unwrap_or_default();
    (drops, heard, net)
}

#[test]
fn dropped_relays_route_a_cut_off_robot_back_to_the_console() {
    // Without relays robot-2, 200 m out, is out of reach once the carrier is back home.
    let (none, heard, net) = drive_out_and_back(0);
    assert!(none.is_empty());
    assert!(!heard, "robot-2 reached the console without any relay");
    assert!(!net.reachable(1, 2));

    let (drops, heard, net) = drive_out_and_back(2);
    // Exactly the two carried relays, dropped going out where the predicted link fades
    // (−72 dBm is ~55 m in open space with the default radio), and well apart.
    assert_eq!(drops.len(), 2, "{drops:?}");
    assert!(drops[0][0] > 40.0 && drops[0][0] < 60.0, "{drops:?}");
    assert!(drops[1][0] - drops[0][0] > 40.0, "{drops:?}");
    // They are live routers: robot-2 reaches the console through them, and they
    // forwarded its pose.
    assert!(heard, "robot-2's pose did not reach the console");
    let console = 4;
    assert!(net.reachable(1, console));
    assert!(net.is_active(2) && net.is_active(3));
    // robot-2's only link is to relay-2, which forwarded its pose.
    assert_eq!(net.forwarded()[3], 1, "{:?}", net.forwarded());
    // The drops show in the partitions: everyone in one group at the end.
    let (_, last) = net.partitions().last().unwrap();
    assert_eq!(last.len(), 1, "{last:?}");
    assert!(last[0].contains(&"relay-2".to_string()), "{last:?}");
}

#[test]
fn carried_relays_are_not_in_the_mesh_until_dropped() {
    let (mut net, _) = line_mesh(2);
    let positions = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.5, 0.0]];
    net.update(0, &OpenSpace, &positions, &ScenarioState::new(5))
        .unwrap();
    // Carried relays ride on the carrier but have no links and no partition group.
    assert!(!net.reachable(2, 4) && !net.reachable(3, 0));
    let (_, groups) = &net.partitions()[0];
    assert_eq!(
        groups,
        &vec![vec![
            "robot-1".to_string(),
            "robot-2".to_string(),
            "console-0".to_string()
        ]]
    );
}

/// A mission on the small world with a harsh radio (path-loss exponent 5, 20 dB a wall),
/// so the carrier's link fades within its first few metres (the first drop was at 43 s
/// with the robots abreast at home; with exploration no longer cut short by unreachable
/// frontiers the carrier goes another way first, so the test runs 90 s).
fn walled_mission(duration_s: f64, carried: u32) -> (Engine, MissionReport) {
    let args = MissionArgs {
        robots: 2,
        seed: 4,
        duration_s,
        quiet: true,
        carry_relays: carried,
        ..MissionArgs::default()
    };
    let mut config = engine_config(&args).unwrap();
    config.radio.wall_loss_db = 20.0;
    config.radio.path_loss_exponent = 5.0;
    let site = generate(WorldKind::Small, 1, "small").unwrap();
    let mut engine = Engine::new(config, site).unwrap();
    while !engine.finished() {
        engine.step().unwrap();
    }
    let (report, _) = build(&engine, None).unwrap();
    (engine, report)
}

#[test]
fn a_mission_carrier_drops_relays_within_count_and_spacing_and_the_plan_is_connected() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let (engine, r) = walled_mission(90.0, 2);
    let names = node_names(2, 3);
    assert_eq!(
        engine
            .net
            .nodes()
            .iter()
            .map(|n| n.name.clone())
            .collect::<Vec<_>>(),
        names
    );
    let relays = &r.relays;
    assert_eq!(relays.carrier.as_deref(), Some("robot-1"));
    assert_eq!(relays.carried, 2);
    assert!(
        !relays.drops.is_empty() && relays.drops.len() <= 2,
        "{relays:?}"
    );
    let spacing = RelayOptions::default().breadcrumb.min_spacing_m;
    let mut fixed: Vec<[f64; 2]> = vec![engine.console_m];
    fixed.extend(engine.relays_m.iter().copied());
    for (k, d) in relays.drops.iter().enumerate() {
        assert_eq!(d.name, format!("relay-{}", k + 2));
        assert_eq!(d.by, "robot-1");
        assert!(d.predicted_rssi_dbm < -72.0, "{d:?}");
        for p in &fixed {
            let gap = (p[0] - d.position_m[0]).hypot(p[1] - d.position_m[1]);
            assert!(gap >= spacing, "{d:?} is {gap} m from {p:?}");
        }
        fixed.push(d.position_m);
        // In the events, and live in the mesh from then on.
        assert!(
            r.events
                .iter()
                .any(|(t, e)| (*t - d.at_s).abs() < 1e-9 && e.contains(&d.name)),
            "{:?}",
            r.events
        );
        let node = names.iter().position(|n| *n == d.name).unwrap();
        assert!(engine.net.is_active(node));
        assert!(
            r.partitions
                .iter()
                .all(|p| (p.at_s >= d.at_s) == p.groups.iter().flatten().any(|n| *n == d.name)),
            "{:?}",
            r.partitions
        );
    }
    // Undropped relays stay out of the mesh.
    for k in relays.drops.len()..2 {
        assert!(!engine.net.is_active(2 + 1 + k));
    }

    // The planner's proposal: every relay links (predicted) to the console or a relay
    // chosen before it, and it covers at least what the standing relay does.
    let plan = relays.plan.as_ref().expect("a relay plan");
    assert!(!plan.proposed_m.is_empty(), "{plan:?}");
    assert!(plan.samples > 0);
    let link = RadioLink {
        config: &engine.config.radio,
        env: &engine.site.world,
    };
    let console = (engine.console_m[0], engine.console_m[1]);
    let standing = (engine.relays_m[0][0], engine.relays_m[0][1]);
    let usable = |a: (f64, f64), b: (f64, f64)| {
        link.predicted_rssi_dbm(a, b) >= RelayOptions::default().plan.min_rssi_dbm
    };
    let standing_connected = usable(console, standing);
    for (k, (p, up)) in plan.proposed_m.iter().zip(&plan.uplinks).enumerate() {
        let uplink_m = match up.as_str() {
            "console-0" => console,
            "relay-1" => {
                assert!(standing_connected, "linked to an unconnected relay");
                standing
            }
            other => {
                let j: usize = other.strip_prefix("proposed-").unwrap().parse().unwrap();
                assert!((1..=k).contains(&j), "proposed-{} links to {other}", k + 1);
                let q = plan.proposed_m[j - 1];
                (q[0], q[1])
            }
        };
        assert!(usable(uplink_m, (p[0], p[1])), "{p:?} to {up}");
    }
    assert!(
        plan.covered_with_proposed >= plan.covered_standing,
        "{plan:?}"
    );
    assert!(
        plan.covered_with_proposed > plan.covered_standing,
        "{plan:?}"
    );
}

#[test]
fn without_the_mesh_robots_map_alone_and_the_report_shows_both() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let dir = tempfile::tempdir().unwrap();
    let args = MissionArgs {
        robots: 2,
        seed: 2,
        duration_s: 8.0,
        quiet: true,
        compare_no_mesh: true,
        out: Some(dir.path().to_path_buf()),
        ..MissionArgs::default()
    };
    let r = simulate(&args).unwrap().report;
    let c = r.compare_no_mesh.as_ref().expect("the comparison");
    // With the mesh the robots and the console talk; without it nothing is delivered.
    assert!(c.mesh.delivered_messages > 0, "{c:?}");
    assert_eq!(c.no_mesh.delivered_messages, 0, "{c:?}");
    assert!(
        c.no_mesh.per_robot.iter().all(|p| p.messages_in == 0),
        "{c:?}"
    );
    assert!(c.mesh.per_robot.iter().all(|p| p.messages_in > 0), "{c:?}");
    assert_eq!(c.no_mesh.objects_found, 0);
    // Each robot still mapped on its own.
    assert!(
        c.no_mesh.per_robot.iter().all(|p| p.coverage > 0.0),
        "{c:?}"
    );
    assert_eq!(c.mesh.coverage, r.coverage);
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("| | mesh | no mesh |"), "{md}");
    assert!(md.contains("| coverage |"), "{md}");
    assert!(md.contains("robot-2 ATE local m"), "{md}");
    assert!(
        md.contains("Proposed relay positions keeping the explored area connected"),
        "{md}"
    );
    let json = std::fs::read_to_string(dir.path().join("report.json")).unwrap();
    assert!(json.contains("\"no_mesh\""));
}
