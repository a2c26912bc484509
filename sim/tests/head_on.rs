//! Two robots meet head-on in a corridor (the agents' own core exploring, lockstep engine,
//! the mesh cut so each explores alone): do they get out of it? Figures in
//! docs/benchmarks.md ("Start poses and head-on meetings").

use meshslam_sim::mission::engine::Engine;
use meshslam_sim::mission::{MissionArgs, engine_config};
use meshslam_sim::world::{Cell, Marks, Site, World};
use meshslam_slam::Pose2;

const LENGTH_M: f64 = 30.0;
const WALL_M: f64 = 0.3;
const TICK_S: f64 = 0.05;

/// A straight corridor `width_m` wide (walls 0.3 m), robots at either end facing in.
fn corridor(width_m: f64) -> Site {
    let res = 0.05;
    let cells = |m: f64| (m / res).round() as i64;
    let (w, h) = (cells(LENGTH_M), cells(width_m + 2.0 * WALL_M));
    let mut world = World::new(res, 0.0, 0.0, w as usize, h as usize, Cell::Wall).expect("world");
    world.fill_cells(
        cells(WALL_M),
        cells(WALL_M),
        w - cells(WALL_M),
        h - cells(WALL_M),
        Cell::Free,
    );
    let mid_m = WALL_M + width_m / 2.0;
    let mut marks = Marks::home_only(Pose2::new(1.5, mid_m, 0.0));
    marks.starts = vec![
        Pose2::new(1.5, mid_m, 0.0),
        Pose2::new(LENGTH_M - 1.5, mid_m, std::f64::consts::PI),
    ];
    Site {
        name: "corridor".into(),
        generated: None,
        world,
        marks,
    }
}

/// What became of the meeting.
#[derive(Debug)]
struct Meeting {
    /// Ticks in which each robot was stopped or deflected by the other.
    robot_collision_ticks: Vec<u64>,
    /// Seconds with the bodies within 5 cm of each other.
    contact_s: f64,
    /// When the last such tick was (s), and the gap between the bodies at the end (m).
    last_contact_s: Option<f64>,
    final_gap_m: f64,
    stuck_back_offs: Vec<u64>,
    final_x_m: Vec<f64>,
    /// The autonomy's state and plan failures at the end.
    states: Vec<String>,
    driven_m: Vec<f64>,
}

fn meet(width_m: f64, duration_s: f64) -> Meeting {
    let args = MissionArgs {
        robots: 2,
        seed: 1,
        duration_s,
        quiet: true,
        carry_relays: 0,
        ..MissionArgs::default()
    };
    let mut config = engine_config(&args).unwrap();
    config.net.mesh_disabled = true;
    let site = corridor(width_m);
    let mut engine = Engine::new(config, site).unwrap();
    let (mut contact_ticks, mut last_contact) = (0_u64, None);
    let mut gap_m = f64::INFINITY;
    while !engine.finished() {
        engine.step().unwrap();
        let (a, b) = (engine.robots[0].drive.pose(), engine.robots[1].drive.pose());
        gap_m = (a.x_m - b.x_m).hypot(a.y_m - b.y_m) - 0.5;
        if gap_m < 0.05 {
            contact_ticks += 1;
            last_contact = Some(engine.now_ns() as f64 * 1e-9);
        }
    }
    Meeting {
        robot_collision_ticks: engine
            .robots
            .iter()
            .map(|r| r.drive.robot_collisions())
            .collect(),
        contact_s: contact_ticks as f64 * TICK_S,
        last_contact_s: last_contact,
        final_gap_m: gap_m,
        stuck_back_offs: engine
            .robots
            .iter()
            .map(|r| r.node.as_ref().unwrap().autonomy().counters().stuck)
            .collect(),
        final_x_m: engine.robots.iter().map(|r| r.drive.pose().x_m).collect(),
        states: engine
            .robots
            .iter()
            .map(|r| {
                let a = r.node.as_ref().unwrap().autonomy();
                format!(
                    "{:?}, {} of {} plans failed",
                    a.state(),
                    a.counters().plan_failures,
                    a.counters().plans
                )
            })
            .collect(),
        driven_m: engine.robots.iter().map(|r| r.drive.distance_m()).collect(),
    }
}

/// A 30 m corridor closed at both ends, robots 27 m apart facing each other: each sees
/// 10 m of it, so both drive to the unseen middle and meet there (after ≈ 34 s). In
/// 1.2 m and 2 m the bodies (0.5 m each) fit side by side: they brush and pass. In 0.9 m
/// they cannot: each sees the corridor closed by the other, its exploration ends
/// (`Explored`) and both stand touching to the end. The stuck back-off (4 s without
/// 0.1 m of progress while following a path) fires at most once; nobody rams the other
/// for long.
#[test]
fn robots_meeting_head_on_in_a_corridor_part_or_stand_off() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let duration_s = 60.0;
    for width_m in [0.9, 1.2, 2.0] {
        let m = meet(width_m, duration_s);
        eprintln!("corridor {width_m} m: {m:?}");
        for &ticks in &m.robot_collision_ticks {
            // Less than 8 s of the minute spent pushing against the other robot.
            assert!(ticks < 160, "{width_m} m: {m:?}");
        }
        assert!(
            m.stuck_back_offs.iter().all(|&n| n <= 2),
            "{width_m} m: {m:?}"
        );
        // Both drove to the middle at least.
        assert!(m.driven_m.iter().all(|&d| d > 10.0), "{width_m} m: {m:?}");
        let met = m.last_contact_s.is_some();
        assert!(met, "{width_m} m: the robots never met: {m:?}");
        if width_m >= 1.2 {
            // They passed each other and parted for good.
            assert!(m.final_x_m[0] > m.final_x_m[1] + 5.0, "{width_m} m: {m:?}");
            assert!(
                m.last_contact_s < Some(duration_s - 10.0),
                "{width_m} m: {m:?}"
            );
            assert!(m.contact_s < 10.0, "{width_m} m: {m:?}");
        } else {
            // The stand-off (docs/mission.md, "Not yet"): both idle, nobody pushing.
            assert!(m.final_gap_m < 0.05, "{width_m} m: {m:?}");
            assert!(m.states.iter().all(|s| s.starts_with("Explored")), "{m:?}");
        }
    }
}

/// Two 6 m × 6 m rooms joined by an 8 m passage `width_m` wide (a box in each room so
/// the sub-maps match), both robots starting abreast in room A (west), facing east.
fn two_rooms(width_m: f64) -> Site {
    let res = 0.05;
    let cells = |m: f64| (m / res).round() as i64;
    let (w, h) = (cells(20.0 + 2.0 * WALL_M), cells(6.0 + 2.0 * WALL_M));
    let mut world = World::new(res, 0.0, 0.0, w as usize, h as usize, Cell::Wall).expect("world");
    let free = |world: &mut World, x0: f64, y0: f64, x1: f64, y1: f64| {
        world.fill_cells(cells(x0), cells(y0), cells(x1), cells(y1), Cell::Free);
    };
    let (lo, hi) = (WALL_M, WALL_M + 6.0);
    free(&mut world, lo, lo, WALL_M + 6.0, hi);
    free(&mut world, WALL_M + 14.0, lo, WALL_M + 20.0, hi);
    let mid_m = WALL_M + 3.0;
    free(
        &mut world,
        WALL_M + 5.9,
        mid_m - width_m / 2.0,
        WALL_M + 14.1,
        mid_m + width_m / 2.0,
    );
    for (x, y) in [(WALL_M + 4.0, WALL_M + 4.8), (WALL_M + 16.5, WALL_M + 0.8)] {
        world.fill_cells(
            cells(x),
            cells(y),
            cells(x + 0.6),
            cells(y + 0.5),
            Cell::Wall,
        );
    }
    let mut marks = Marks::home_only(Pose2::new(WALL_M + 1.5, mid_m, 0.0));
    marks.starts = vec![
        Pose2::new(WALL_M + 1.5, mid_m - 0.45, 0.0),
        Pose2::new(WALL_M + 1.5, mid_m + 0.45, 0.0),
    ];
    Site {
        name: "two-rooms".into(),
        generated: None,
        world,
        marks,
    }
}

/// Sends robot `i` (0-based) the operator's go-to to `world_m` (simulator frame), placed
/// in the global frame through robot 1's start pose and the master's placement of it.
fn go_to(engine: &mut Engine, i: usize, world_m: (f64, f64)) {
    use meshslam_wire::{Command, Envelope, MissionCommand, NodeId, RobotId, encode, keys};
    let start1 = engine.site.marks.starts[0];
    let g1 = engine.robots[0]
        .node
        .as_ref()
        .unwrap()
        .global_map()
        .global_from_local(RobotId(1))
        .expect("robot 1 placed");
    let local1 = start1.inverse().transform_point(world_m.0, world_m.1);
    let (x, y) = g1.transform_point(local1.0, local1.1);
    let now = engine.now_ns();
    let node = engine.robots[i].node.as_mut().unwrap();
    let robot = node.options().robot;
    let key = keys::robot(&node.options().mission, robot, keys::Topic::Cmd);
    let cmd = Command::Mission(MissionCommand::GoTo {
        x_m: x as f32,
        y_m: y as f32,
    });
    let bytes = encode(&Envelope::new(NodeId::Console(1), 1, now, cmd)).unwrap();
    node.on_message(now, &key, &bytes).unwrap();
}

/// Steps until robot `i` is within `radius_m` of `world_m` (true) or `seconds` passed.
fn drive_until_near(
    engine: &mut Engine,
    targets: &[(usize, (f64, f64))],
    radius_m: f64,
    seconds: f64,
) -> bool {
    let until = engine.now_ns() + (seconds * 1e9) as u64;
    while engine.now_ns() < until && !engine.finished() {
        engine.step().unwrap();
        let near = targets.iter().all(|&(i, (x, y))| {
            let p = engine.robots[i].drive.pose();
            (p.x_m - x).hypot(p.y_m - y) <= radius_m
        });
        if near {
            return true;
        }
    }
    false
}

/// Two robots sent through a 0.9 m passage from opposite ends at once (the bodies are
/// 0.5 m: they cannot pass in it). With the right of way (the default) robot 2 backs out
/// of robot 1's way and both get through; with it off they meet nose to nose and neither
/// arrives: the stand-off the rule exists for.
#[test]
fn robots_sent_through_a_narrow_passage_from_both_ends_give_way_by_id() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let room_a = (WALL_M + 2.5, WALL_M + 3.0);
    let room_b = (WALL_M + 17.5, WALL_M + 3.0);
    let mut outcomes = Vec::new();
    for right_of_way in [true, false] {
        let args = MissionArgs {
            robots: 2,
            seed: 1,
            duration_s: 900.0,
            quiet: true,
            carry_relays: 0,
            standing_relays: 0,
            no_danger_marks: true,
            ..MissionArgs::default()
        };
        let mut config = engine_config(&args).unwrap();
        config.right_of_way = right_of_way;
        let mut engine = Engine::new(config, two_rooms(0.9)).unwrap();
        // Both explore until robot 1, master, has placed both (sub-maps matched), and each
        // has seen both rooms (a go-to plans on the robot's own map).
        while !engine.robots.iter().all(|r| {
            let node = r.node.as_ref().unwrap();
            node.global_from_local().is_some()
                && node.autonomy().state()
                    == meshslam_agent::node::autonomy::AutonomyState::Explored
        }) {
            assert!(
                engine.now_ns() < 400_000_000_000,
                "not placed and explored in 400 s"
            );
            engine.step().unwrap();
        }
        let explored_s = engine.now_ns() as f64 * 1e-9;
        // Robot 2 to room B, robot 1 to room A (they may meet on the way).
        go_to(&mut engine, 0, room_a);
        go_to(&mut engine, 1, room_b);
        let apart = drive_until_near(&mut engine, &[(0, room_a), (1, room_b)], 0.6, 120.0);
        // Then both at once the other way: they meet in the passage.
        go_to(&mut engine, 0, room_b);
        go_to(&mut engine, 1, room_a);
        let swapped_ns = engine.now_ns();
        let swapped = drive_until_near(&mut engine, &[(0, room_b), (1, room_a)], 0.6, 150.0);
        let took_s = (engine.now_ns() - swapped_ns) as f64 * 1e-9;
        let gave_way: Vec<u64> = engine
            .robots
            .iter()
            .map(|r| r.node.as_ref().unwrap().autonomy().counters().gave_way)
            .collect();
        let contact: Vec<u64> = engine
            .robots
            .iter()
            .map(|r| r.drive.robot_collisions())
            .collect();
        eprintln!(
            "passage, right of way {right_of_way}: explored at {explored_s:.0} s, apart {apart}, \
             swapped {swapped} in {took_s:.0} s, gave way {gave_way:?}, contact ticks {contact:?}"
        );
        outcomes.push((right_of_way, apart, swapped, gave_way, contact));
    }
    let (_, apart, swapped, gave_way, _) = &outcomes[0];
    assert!(*apart && *swapped, "{outcomes:?}");
    assert_eq!(gave_way[0], 0, "robot 1 has the right of way: {outcomes:?}");
    assert!(gave_way[1] >= 1, "{outcomes:?}");
    let (_, _, swapped_off, gave_way_off, _) = &outcomes[1];
    assert!(
        !swapped_off,
        "without the rule they stand off: {outcomes:?}"
    );
    assert_eq!(gave_way_off, &vec![0, 0]);
}
