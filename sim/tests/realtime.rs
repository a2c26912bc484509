//! The real-time mission: the sensor bus between the simulator and a real agent drive,
//! and a short real-time mission with real agents over real Zenoh sessions.

use std::sync::Arc;
use std::time::{Duration, Instant};

use meshslam_agent::clock::Clock;
use meshslam_agent::drive::bus::{BusDrive, BusParams};
use meshslam_agent::drive::{Motion, SensorDriver};
use meshslam_relay::mesh::{MeshConfig, MeshMode, open_session};
use meshslam_sim::mission::engine::{Engine, MISSION};
use meshslam_sim::mission::{MissionArgs, engine_config};
use meshslam_sim::realtime::bus::BusServer;
use meshslam_sim::realtime::{MonotonicClock, RealtimeOptions, frame, simulate};
use meshslam_sim::world::generate::{WorldKind, generate};
use meshslam_slam::Pose2;
use meshslam_wire::keys;
use meshslam_wire::{Envelope, MissionId, NodeId, RobotId, encode};

fn one_robot_engine() -> Engine {
    let args = MissionArgs {
        robots: 1,
        duration_s: 60.0,
        quiet: true,
        ..MissionArgs::default()
    };
    let mut engine = Engine::new(
        engine_config(&args).unwrap(),
        generate(WorldKind::Small, 1, "small").unwrap(),
    )
    .unwrap();
    engine.robots[0].node = None;
    engine
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bus_drive_takes_frames_drives_the_robot_and_survives_malformed_frames() {
    let _alone = crate::WALL_CLOCK.write().await;
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let mission = MissionId::new(MISSION).unwrap();
    let robot = RobotId(1);
    let mut server = BusServer::open("tcp/127.0.0.1:0", &mission, 1, clock.clone())
        .await
        .unwrap();
    let endpoints = server.endpoints().await;
    let mut drive = BusDrive::open(
        BusParams {
            robot,
            mission: mission.clone(),
            connect: endpoints.clone(),
            stale_ns: 500_000_000,
            robot_from_laser: Pose2::new(0.1, 0.0, 0.0),
        },
        clock.clone(),
    )
    .await
    .unwrap();
    let counters = drive.counters();
    // A rogue client of the bus router: garbage, and a valid frame from a robot.
    let rogue = open_session(
        &MeshConfig {
            connect: endpoints,
            multicast_scouting: false,
            gossip_scouting: false,
            ..MeshConfig::default()
        },
        MeshMode::Client,
        "rogue",
    )
    .await
    .unwrap();
    let key = keys::bus_sensors(&mission, robot);
    let mut engine = one_robot_engine();
    let start_pose = engine.robots[0].drive.pose();

    let deadline = Instant::now() + Duration::from_secs(20);
    let mut scans = 0;
    let mut frames_after_malformed = None;
    let mut sent_links = Vec::new();
    let mut taken_links = None;
    loop {
        assert!(
            Instant::now() < deadline,
            "bus test timed out: {:?}, server {:?}, driven {} m",
            counters.snapshot(),
            server.stats(),
            engine.robots[0].drive.distance_m()
        );
        let now_ns = clock.now_ns();
        // The simulator: apply the newest request, move, sense, publish.
        let commands = server.commands(now_ns, 1_000_000_000);
        let k = engine.tick;
        let inputs = engine.step_external(&commands).unwrap();
        let f = frame::frame_of(k, &inputs[0], 90.0).unwrap();
        sent_links.push(
            f.radio_links
                .clone()
                .expect("the radio model reports links"),
        );
        server.publish(0, f.clone(), engine.now_ns()).await;
        let s = counters.snapshot();
        if s.malformed < 2 {
            rogue.put(key.clone(), vec![0xFF_u8; 40]).await.unwrap();
            let wrong = Envelope::new(NodeId::Robot(RobotId(7)), 1, now_ns, f);
            rogue
                .put(key.clone(), encode(&wrong).unwrap())
                .await
                .unwrap();
        } else if frames_after_malformed.is_none() {
            frames_after_malformed = Some(s.frames);
        }
        // The agent's side: take what came, drive forward.
        drive
            .step(
                clock.now_ns(),
                Motion::Twist {
                    v_mps: 0.3,
                    omega_radps: 0.0,
                },
            )
            .unwrap();
        if drive.take_scan().unwrap().is_some() {
            scans += 1;
        }
        if let Some(links) = drive.take_radio_links() {
            taken_links = Some(links);
        }
        let moved_m = engine.robots[0].drive.distance_m();
        let after = frames_after_malformed.is_some_and(|n| s.frames > n + 5);
        if moved_m > 0.2 && scans >= 3 && after && drive.odometry().is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let s = counters.snapshot();
    assert!(s.malformed >= 2, "{s:?}");
    // The radio's link report came through the bus as the simulator sent it.
    let taken_links = taken_links.expect("a radio link report from the bus");
    assert!(sent_links.contains(&taken_links), "{taken_links:?}");
    assert!(s.motion_sent > 0 && server.stats().motion_received > 0);
    assert!(!drive.is_stale());
    let end = engine.robots[0].drive.pose();
    assert!(
        (end.x_m - start_pose.x_m).hypot(end.y_m - start_pose.y_m) > 0.1,
        "the robot did not move: {start_pose:?} -> {end:?}"
    );
    // The bus goes quiet: the drive notices and stops the robot.
    let quiet_deadline = Instant::now() + Duration::from_secs(10);
    while !drive.is_stale() {
        assert!(
            Instant::now() < quiet_deadline,
            "the drive never saw the bus go quiet"
        );
        drive
            .step(
                clock.now_ns(),
                Motion::Twist {
                    v_mps: 0.3,
                    omega_radps: 0.0,
                },
            )
            .unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(counters.snapshot().stale_outages, 1);
    assert!(drive.odometry().is_none());
    server.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_short_realtime_mission_localises_every_robot() {
    let _alone = crate::WALL_CLOCK.write().await;
    let args = MissionArgs {
        robots: 2,
        duration_s: 20.0,
        realtime: true,
        quiet: true,
        standing_relays: 2,
        ..MissionArgs::default()
    };
    let feed_dir = tempfile::tempdir().unwrap();
    let feed_path = feed_dir.path().join("links.json");
    let outcome = simulate(
        &args,
        &RealtimeOptions {
            links_out: Some(feed_path.clone()),
            ..RealtimeOptions::default()
        },
        Arc::new(MonotonicClock::new()),
    )
    .await
    .unwrap();
    // The radio model's link table was written twice a second: the last one names every
    // active node (2 robots, 2 standing relays, the console; the carried relays were not
    // dropped in 20 s on the small world or are listed once dropped) and every pair once.
    let feed = meshslam_sim::impair::feed::LinkFeed::read(&feed_path).unwrap();
    assert!(feed.seq >= 30, "{} feeds in 20 s", feed.seq + 1);
    for n in ["robot-1", "robot-2", "relay-1", "relay-2", "console-0"] {
        assert!(
            feed.nodes.iter().any(|m| m == n),
            "{n} not in {:?}",
            feed.nodes
        );
    }
    let k = feed.nodes.len();
    assert_eq!(feed.links.len(), k * (k - 1) / 2);
    assert!(feed.links.iter().any(|l| l.up), "{feed:?}");
    assert!(feed.stamp_ns >= 19_000_000_000, "{}", feed.stamp_ns);
    let r = &outcome.report;
    let rt = r.realtime.as_ref().expect("realtime section");
    assert_eq!(r.per_robot.len(), 2);
    for (p, a) in r.per_robot.iter().zip(&rt.agents) {
        assert!(a.stopped_cleanly, "{a:?}");
        // The agent drove the simulated robot over the bus and mapped on its own.
        assert!(p.driven_m > 0.5, "{}: drove {} m", p.name, p.driven_m);
        assert!(p.scans > 20, "{}: {} scans", p.name, p.scans);
        let ate = p.ate_local.expect("localised");
        assert!(ate.start_aligned.rmse_m < 1.0, "{}: {ate:?}", p.name);
    }
    assert!(r.coverage > 0.0, "{r:?}");
    assert!(
        rt.bus.frames_sent > 0 && rt.bus.motion_received > 0,
        "{rt:?}"
    );
    assert_eq!(rt.bus.motion_malformed, 0);
    // The console's danger-zone marks reached every agent over the real mesh.
    assert!(
        r.danger.marks > 0 && r.danger.mark_messages > 0,
        "{:?}",
        r.danger
    );
    for p in &r.per_robot {
        assert!(
            p.danger_marks_applied > 0,
            "{}: applied {} danger marks, {} pending",
            p.name,
            p.danger_marks_applied,
            p.danger_marks_pending
        );
    }
    // Every agent's status told the console its radio links (from the bus frames).
    for id in [1u16, 2] {
        let with_links = r.console_statuses_with_links.get(&id).copied();
        assert!(
            with_links.is_some_and(|n| n > 0),
            "robot {id}: {with_links:?} of {:?} statuses reported radio links",
            r.console_statuses.get(&id)
        );
    }
    // The mesh between the agents went through the forwarder.
    assert!(rt.mesh_bytes_forwarded > 0, "{rt:?}");
    assert_eq!(rt.tick_lag.ticks, outcome.timing.ticks);
}
