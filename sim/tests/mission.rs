//! The main job, shortened: lockstep missions on the small shipped world.

use std::io::{Read, Write};

use meshslam_sim::mission::{MissionArgs, report::to_json, serve, simulate, simulate_with};

/// `GET path` on the console's web server (plain HTTP/1.1, the whole answer).
fn http_get(addr: std::net::SocketAddr, path: &str) -> String {
    let mut stream = std::net::TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut answer = String::new();
    stream.read_to_string(&mut answer).unwrap();
    answer
}

fn short(seed: u64, duration_s: f64) -> MissionArgs {
    MissionArgs {
        robots: 2,
        seed,
        duration_s,
        quiet: true,
        ..MissionArgs::default()
    }
}

#[test]
fn a_short_lockstep_mission_explores_and_talks() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    // The operator's console served while it runs (as the main job does), fed what
    // reaches the simulated console.
    let console = serve::serve("127.0.0.1:0", "test mission".into()).unwrap();
    let outcome = simulate_with(&short(1, 20.0), Some(console.tap())).unwrap();
    let state = http_get(console.http_addr(), "/api/state");
    let teleop = http_get(console.http_addr(), "/api/robots/1/teleop");
    console.stop().unwrap();
    let body = state.split("\r\n\r\n").nth(1).unwrap_or("");
    let snapshot: serde_json::Value = serde_json::from_str(body).expect("the console's state");
    let shown = snapshot["robots"].as_array().unwrap();
    assert_eq!(shown.len(), 2, "{snapshot}");
    assert!(shown.iter().all(|r| !r["pose"].is_null()), "{snapshot}");
    // The robots' radios reported their links: the console shows them and the mesh as
    // one connected part (nothing cuts it in this mission).
    let links = snapshot["links"].as_array().unwrap();
    assert!(
        links.iter().any(|l| l["up"] == true),
        "links from the robots' status: {snapshot}"
    );
    assert_eq!(
        snapshot["partitions"].as_array().map(Vec::len),
        Some(1),
        "{snapshot}"
    );
    assert!(!teleop.contains(" 200 "), "a view-only console: {teleop}");
    let r = &outcome.report;
    assert_eq!(r.per_robot.len(), 2);
    for p in &r.per_robot {
        // The robots drove off on their own, mapped, and did not ram walls much.
        assert!(p.driven_m > 1.0, "{}: drove {} m", p.name, p.driven_m);
        assert!(p.scans >= 150, "{}: {} scans", p.name, p.scans);
        assert!(p.coverage > 0.02, "{}: coverage {}", p.name, p.coverage);
        assert!(p.plans >= 2, "{}: {} plans", p.name, p.plans);
        let ate = p.ate_local.expect("ATE");
        assert!(ate.start_aligned.rmse_m < 1.0, "{}: {ate:?}", p.name);
        // Each robot heard the other over the simulated mesh.
        assert!(
            p.messages_in > 50,
            "{}: {} messages in",
            p.name,
            p.messages_in
        );
        assert_eq!(p.messages_rejected, 0, "{}", p.name);
    }
    // The union covers more than either robot alone.
    let best_alone = r
        .per_robot
        .iter()
        .map(|p| p.coverage)
        .fold(0.0_f64, f64::max);
    assert!(r.coverage >= best_alone && r.coverage > 0.05, "{r:?}");
    // Poses reached the console at home.
    assert!(
        r.console_poses.values().all(|&n| n > 50),
        "{:?}",
        r.console_poses
    );
    assert!(r.traffic["pose"].delivered > 0);
}

#[test]
fn same_seed_same_bytes_other_seed_differs() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let a = to_json(&simulate(&short(7, 6.0)).unwrap().report).unwrap();
    let b = to_json(&simulate(&short(7, 6.0)).unwrap().report).unwrap();
    assert_eq!(a, b, "two runs with the same seed differ");
    let c = to_json(&simulate(&short(8, 6.0)).unwrap().report).unwrap();
    assert_ne!(a, c, "a different seed gave the same report");
}

#[test]
fn a_scenario_partition_shows_in_the_report() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.toml");
    std::fs::write(
        &path,
        r#"
name = "isolate-robot-2"
description = "robot-2 cut off from everyone for 3 s"

[[event]]
at_s = 2.0
action = "partition"
nodes = ["robot-2"]

[[event]]
at_s = 5.0
action = "heal"
"#,
    )
    .unwrap();
    let out = dir.path().join("out");
    let args = MissionArgs {
        scenario: Some(path),
        out: Some(out.clone()),
        ..short(3, 7.0)
    };
    let r = simulate(&args).unwrap().report;
    assert_eq!(r.scenario.as_deref(), Some("isolate-robot-2"));
    // robot-2 alone in a group between 2 s and 5 s, everyone together before and after.
    let alone = r.partitions.iter().find(|p| {
        p.groups.iter().any(|g| g == &["robot-2".to_string()]) && (2.0..5.0).contains(&p.at_s)
    });
    assert!(alone.is_some(), "{:?}", r.partitions);
    let last = r.partitions.last().unwrap();
    assert!(
        last.at_s >= 5.0 && last.groups.len() == 1,
        "{:?}",
        r.partitions
    );
    // Messages to and from robot-2 were unreachable meanwhile.
    assert!(r.traffic["pose"].unreachable > 0, "{:?}", r.traffic);
    for f in [
        "report.json",
        "timing.json",
        "robot-1.truth.txt",
        "robot-1.estimate.txt",
        "robot-1.map.pgm",
        "robot-1.map.png",
        "world-map.png",
        "world-map.yaml",
    ] {
        assert!(out.join(f).is_file(), "{f} not written");
    }
    let written = std::fs::read_to_string(out.join("report.json")).unwrap();
    assert_eq!(written, to_json(&r).unwrap());
}

/// Issue 4, test 1: three robots that do not know where the others started; at the end of
/// the default mission every robot's trajectory, in the global frame it adopted from the
/// master, is within 0.2 m of ground truth under ONE transform for all of them.
#[test]
fn three_robots_with_unknown_starts_share_one_global_frame_within_0_2_m() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let args = MissionArgs {
        quiet: true,
        ..MissionArgs::default()
    };
    assert_eq!(args.robots, 3);
    let r = simulate(&args).unwrap().report;
    let fit = r
        .global_common_fit
        .as_ref()
        .expect("robots placed in the global frame");
    assert_eq!(fit.robots.len(), 3, "not every robot was placed: {fit:?}");
    for p in &fit.robots {
        assert!(p.end_error_m < 0.2, "{}: {fit:?}", p.name);
        assert!(p.ate.rmse_m < 0.2, "{}: {fit:?}", p.name);
    }
}

/// Issues 5 and 6: the console marks the site's danger zones at the start; the robots get
/// them over the simulated mesh and plan around them. A zone is put where robot-1 drove in
/// a run without marks (so that run entered it, by construction); with the marks no robot
/// enters it.
#[test]
fn robots_keep_out_of_the_danger_zones_the_console_marks() {
    use meshslam_sim::mission::engine::Engine;
    use meshslam_sim::mission::{engine_config, load_world, report};
    use meshslam_sim::world::DangerZone;

    let _shared = crate::WALL_CLOCK.blocking_read();
    let run = |args: &MissionArgs, zones: Vec<DangerZone>| {
        let mut site = load_world(&args.world).unwrap();
        site.marks.danger_zones = zones;
        let mut engine = Engine::new(engine_config(args).unwrap(), site).unwrap();
        while !engine.finished() {
            engine.step().unwrap();
        }
        engine
    };
    let unmarked = MissionArgs {
        no_danger_marks: true,
        ..short(1, 16.0)
    };
    let blind = run(&unmarked, Vec::new());
    let home = blind.site.marks.home;
    let on_the_way = blind.robots[0]
        .truth
        .iter()
        .map(|t| t.pose)
        .find(|p| (p.x_m - home.x_m).hypot(p.y_m - home.y_m) >= 2.5)
        .expect("robot-1 drove 2.5 m from home");
    let zone = DangerZone {
        label: "test".into(),
        min_x_m: on_the_way.x_m - 0.4,
        min_y_m: on_the_way.y_m - 0.4,
        max_x_m: on_the_way.x_m + 0.4,
        max_y_m: on_the_way.y_m + 0.4,
    };
    let without = report::build(&run(&unmarked, vec![zone.clone()]), None)
        .unwrap()
        .0;
    assert!(without.danger.entries >= 1, "{:?}", without.danger);
    assert_eq!(without.danger.marks, 0);
    let with = report::build(&run(&short(1, 16.0), vec![zone]), None)
        .unwrap()
        .0;
    assert!(with.danger.marks >= 1 && with.danger.mark_messages >= 2);
    for p in &with.per_robot {
        assert_eq!(p.danger_entries, 0, "{}: {:?}", p.name, with.danger);
        assert_eq!(
            p.danger_marks_applied, with.danger.marks as u64,
            "{}",
            p.name
        );
        assert!(p.driven_m > 1.0, "{}: drove {} m", p.name, p.driven_m);
        assert_eq!(p.messages_rejected, 0, "{}", p.name);
    }
}

/// The console's return-home command, as the mesh delivers it to a robot: the robot's own
/// autonomy plans the way back to its local origin (where it was set down) and drives it.
#[test]
fn a_robot_told_to_return_home_drives_back_to_where_it_started() {
    use meshslam_sim::mission::engine::{Engine, MISSION};
    use meshslam_sim::mission::{engine_config, load_world};
    use meshslam_wire::keys::{self, Topic};
    use meshslam_wire::{Command, Envelope, MissionCommand, MissionId, NodeId, RobotId, encode};

    let _shared = crate::WALL_CLOCK.blocking_read();
    let args = short(1, 80.0);
    let mut engine = Engine::new(
        engine_config(&args).unwrap(),
        load_world(&args.world).unwrap(),
    )
    .unwrap();
    let distance =
        |a: &meshslam_slam::Pose2, b: &meshslam_slam::Pose2| (a.x_m - b.x_m).hypot(a.y_m - b.y_m);
    while engine.now_ns() < 30_000_000_000 {
        engine.step().unwrap();
    }
    let start = engine.robots[0].truth[0].pose;
    let away = engine.robots[0].truth.last().unwrap().pose;
    assert!(
        distance(&start, &away) > 2.0,
        "robot 1 explored away from its start: {away:?} vs {start:?}"
    );
    let now_ns = engine.now_ns();
    let command = Envelope::new(
        NodeId::Console(0),
        1,
        now_ns,
        Command::Mission(MissionCommand::ReturnHome),
    );
    let key = keys::robot(&MissionId::new(MISSION).unwrap(), RobotId(1), Topic::Cmd);
    engine.robots[0]
        .node
        .as_mut()
        .unwrap()
        .on_message(now_ns, &key, &encode(&command).unwrap())
        .unwrap();
    while !engine.finished() {
        engine.step().unwrap();
    }
    let end = engine.robots[0].truth.last().unwrap().pose;
    eprintln!(
        "return home: {:.2} m from the start after 30 s exploring, {:.2} m after 50 s of return-home",
        distance(&start, &away),
        distance(&start, &end)
    );
    assert!(
        distance(&start, &end) < 1.0,
        "robot 1 ended {end:?}, its start was {start:?}"
    );
}
