use meshslam_slam::sensor::OdometryInput;
use meshslam_wire::{Envelope, MissionCommand, decode, encode};

use super::*;
use crate::config::AgentConfig;

fn node(robot: u16) -> RobotNode {
    let config = AgentConfig {
        robot_id: robot,
        ..AgentConfig::default()
    };
    RobotNode::new(NodeOptions::from_config(&config, true).unwrap())
}

fn command_bytes(cmd: Command, stamp_ns: u64) -> Vec<u8> {
    encode(&Envelope::new(NodeId::Console(1), 0, stamp_ns, cmd)).unwrap()
}

#[test]
fn teleop_drives_until_its_ttl_then_stops() {
    let mut n = node(2);
    let key = keys::robot(&n.options().mission, RobotId(2), Topic::Cmd);
    let cmd = Command::Teleop {
        v_mps: 0.3,
        omega_radps: 0.1,
        expires_at_ns: 1_000 + 500_000_000,
    };
    n.on_message(10_000, &key, &command_bytes(cmd, 1_000))
        .unwrap();
    assert!(matches!(n.motion(10_000), Motion::Twist { .. }));
    assert_eq!(n.mode(10_000), Mode::Teleop);
    assert_eq!(n.motion(10_000 + 500_000_000), Motion::Stop);
    assert_eq!(n.counters().commands_applied, 1);
}

#[test]
fn estop_latches_and_other_commands_are_refused() {
    let mut n = node(1);
    let key = keys::robot(&n.options().mission, RobotId(1), Topic::Cmd);
    let estop = Command::Mission(MissionCommand::EStop);
    n.on_message(5, &key, &command_bytes(estop, 5)).unwrap();
    let explore = Command::Mission(MissionCommand::Explore);
    n.on_message(6, &key, &command_bytes(explore, 6)).unwrap();
    assert_eq!(n.mode(7), Mode::EStopped);
    assert_eq!(n.motion(7), Motion::Stop);
    assert_eq!(n.counters().commands_rejected, 1);
}

#[test]
fn bad_input_is_rejected_whole_and_counted() {
    let mut n = node(1);
    let m = n.options().mission.clone();
    let cmd_key = keys::robot(&m, RobotId(1), Topic::Cmd);
    // Garbage bytes.
    assert!(matches!(
        n.on_message(1, &cmd_key, &[1, 2, 3]),
        Err(InputError::Wire { .. })
    ));
    // A status on the command key.
    let status = encode(&Envelope::new(
        NodeId::Robot(RobotId(4)),
        0,
        1,
        meshslam_wire::samples::status(),
    ))
    .unwrap();
    assert!(matches!(
        n.on_message(1, &cmd_key, &status),
        Err(InputError::KindMismatch { .. })
    ));
    // Another mission.
    let other = keys::robot(
        &MissionId::new("elsewhere").unwrap(),
        RobotId(1),
        Topic::Cmd,
    );
    let estop = command_bytes(Command::Mission(MissionCommand::EStop), 1);
    assert!(matches!(
        n.on_message(1, &other, &estop),
        Err(InputError::OtherMission { .. })
    ));
    // Not a key at all.
    assert!(n.on_message(1, "nope", &estop).is_err());
    assert_eq!(n.counters().messages_rejected, 4);
    assert_eq!(n.mode(2), node(1).mode(2), "nothing was applied");
}

#[test]
fn peers_status_is_kept_and_own_messages_refused() {
    let mut n = node(1);
    let m = n.options().mission.clone();
    let bytes = encode(&Envelope::new(
        NodeId::Robot(RobotId(3)),
        0,
        1,
        meshslam_wire::samples::status(),
    ))
    .unwrap();
    n.on_message(9, &keys::robot(&m, RobotId(3), Topic::Status), &bytes)
        .unwrap();
    let peer = &n.peers()[&NodeId::Robot(RobotId(3))];
    assert!(peer.last_status.is_some());
    assert_eq!(peer.last_heard_ns, Some(9));
    let own = encode(&Envelope::new(
        NodeId::Robot(RobotId(1)),
        0,
        1,
        meshslam_wire::samples::status(),
    ))
    .unwrap();
    assert!(matches!(
        n.on_message(9, &keys::robot(&m, RobotId(1), Topic::Status), &own),
        Err(InputError::Own { .. })
    ));
}

#[test]
fn poll_publishes_status_and_pose_at_their_rates_with_sequence_numbers() {
    let mut n = node(5);
    n.on_sensors(&SensorInput {
        odometry: Some(OdometrySample {
            odometry: OdometryInput {
                stamp_ns: 1,
                odom_from_robot: Pose2::IDENTITY,
            },
            v_mps: 0.0,
            omega_radps: 0.0,
        }),
        ..SensorInput::default()
    });
    let m = n.options().mission.clone();
    let status_key = keys::robot(&m, RobotId(5), Topic::Status);
    let mut statuses = Vec::new();
    // 10 s in 10 ms steps.
    for step in 1..=1000u64 {
        for o in n.poll(step * 10_000_000) {
            if o.key == status_key {
                assert_eq!(o.class, TrafficClass::Control);
                statuses.push(decode::<Status>(&o.bytes).unwrap());
            }
        }
    }
    let hz = n.options().rates.status_hz;
    #[allow(clippy::cast_precision_loss)]
    let got = statuses.len() as f64;
    assert!((got - 10.0 * hz).abs() <= 1.0, "{got} statuses at {hz} Hz");
    assert!(n.counters().bytes_out > 0);
}

fn mark_bytes(mark: &meshslam_wire::MapMark) -> Vec<u8> {
    encode(&Envelope::new(NodeId::Console(0), 0, 1, mark.clone())).unwrap()
}

#[test]
fn a_received_danger_mark_is_applied_and_a_removal_lifts_it() {
    let mut n = node(1);
    let m = n.options().mission.clone();
    assert!(n.subscriptions().contains(&keys::all_marks(&m)));
    let mut zone = meshslam_wire::samples::map_mark();
    zone.frame = Frame::Local;
    let key = keys::mark(&m, zone.id);
    n.on_message(1, &key, &mark_bytes(&zone)).unwrap();
    // A danger zone in the global frame cannot be placed before a master merged us.
    let mut global = zone.clone();
    global.id = 4;
    global.frame = Frame::Global;
    n.on_message(1, &keys::mark(&m, 4), &mark_bytes(&global))
        .unwrap();
    assert!(matches!(n.motion(10), Motion::Autonomous | Motion::Stop));
    let applied = n.autonomy().keep_out().to_vec();
    assert_eq!(applied.len(), 1, "{applied:?}");
    assert!((applied[0].x_m - 12.5).abs() < 1e-6 && (applied[0].radius_m - 2.0).abs() < 1e-6);
    let c = n.marks().counters();
    assert_eq!((c.danger_zones_applied, c.pending_global), (1, 1));
    // Bad marks are rejected whole and counted: garbage, a robot as sender, wrong id.
    assert!(n.on_message(2, &key, &[0xff, 1]).is_err());
    let from_robot = encode(&Envelope::new(
        NodeId::Robot(RobotId(2)),
        0,
        1,
        zone.clone(),
    ))
    .unwrap();
    assert!(matches!(
        n.on_message(2, &key, &from_robot),
        Err(InputError::Mark { .. })
    ));
    assert!(
        n.on_message(2, &keys::mark(&m, 99), &mark_bytes(&zone))
            .is_err()
    );
    assert_eq!(n.counters().messages_rejected, 3);
    // The removal lifts it at the next plan.
    let mut gone = zone.clone();
    gone.removed = true;
    n.on_message(3, &key, &mark_bytes(&gone)).unwrap();
    n.motion(2_000_000_000);
    assert!(n.autonomy().keep_out().is_empty());
    assert_eq!(n.marks().live().len(), 1, "the global one is still held");
    assert_eq!(n.marks().counters().removed, 1);
}

/// One robot on the synthetic drive (real local SLAM), standing still until told
/// otherwise, stepped in 100 ms of simulated time.
struct Rig {
    n: RobotNode,
    drive: crate::drive::synthetic::SyntheticDrive,
    now_ns: u64,
}

const STEP_NS: u64 = 100_000_000;

impl Rig {
    fn new() -> Self {
        use crate::drive::synthetic::{SyntheticDrive, SyntheticParams};
        let config = AgentConfig {
            robot_id: 1,
            explore_at_start: false,
            may_be_master: false,
            ..AgentConfig::default()
        };
        let mut rig = Self {
            n: RobotNode::new(NodeOptions::from_config(&config, true).unwrap()),
            drive: SyntheticDrive::new(&SyntheticParams {
                seed: 7,
                robot_id: 1,
                room_width_m: 12.0,
                room_height_m: 9.0,
            }),
            now_ns: 0,
        };
        // Six seconds standing still: local SLAM processes a scan at least every 5 s, and
        // after the second one the rendered local map shows what lies ahead to plan on.
        rig.run_s(6, None);
        rig
    }

    /// One step with the robot's `global_from_local` as given.
    fn step(&mut self, global_from_local: Option<Pose2>) -> Motion {
        use crate::drive::SensorDriver;
        self.now_ns += STEP_NS;
        let motion = self.n.motion_placed(self.now_ns, global_from_local);
        self.drive.step(self.now_ns, motion).unwrap();
        let input = SensorInput {
            odometry: self.drive.odometry(),
            gyro: self.drive.gyro(),
            scan: self.drive.take_scan().unwrap(),
            ..SensorInput::default()
        };
        self.n.on_sensors(&input);
        motion
    }

    fn run_s(&mut self, seconds: u64, global_from_local: Option<Pose2>) {
        for _ in 0..seconds * 1_000_000_000 / STEP_NS {
            self.step(global_from_local);
        }
    }

    /// Steps until the autonomy arrived (at most `seconds`); the steps taken.
    fn run_to_arrival(&mut self, seconds: u64, global_from_local: Option<Pose2>) -> u64 {
        for k in 1..=seconds * 1_000_000_000 / STEP_NS {
            self.step(global_from_local);
            if self.n.autonomy().state() == autonomy::AutonomyState::Arrived {
                return k;
            }
        }
        panic!(
            "not arrived in {seconds} s: {:?} at {:?}",
            self.n.autonomy().state(),
            self.n.local_from_robot()
        );
    }

    fn mark(&mut self, mark: &meshslam_wire::MapMark) {
        let key = keys::mark(&self.n.options().mission, mark.id);
        self.n
            .on_message(self.now_ns, &key, &mark_bytes(mark))
            .unwrap();
    }

    fn command(&mut self, c: MissionCommand) {
        let key = keys::robot(&self.n.options().mission, RobotId(1), Topic::Cmd);
        let bytes = command_bytes(Command::Mission(c), self.now_ns);
        self.n.on_message(self.now_ns, &key, &bytes).unwrap();
    }

    fn local_xy(&self) -> (f64, f64) {
        let p = self.n.local_from_robot();
        (p.x_m, p.y_m)
    }
}

fn point_mark(
    id: u32,
    kind: meshslam_wire::MarkKind,
    x_m: f32,
    y_m: f32,
) -> meshslam_wire::MapMark {
    meshslam_wire::MapMark {
        id,
        kind,
        x_m,
        y_m,
        radius_m: 0.0,
        frame: Frame::Local,
        for_robot: None,
        label: String::new(),
        removed: false,
    }
}

fn goal_for(robot: u16, id: u32, x_m: f32, y_m: f32) -> meshslam_wire::MapMark {
    meshslam_wire::MapMark {
        for_robot: Some(RobotId(robot)),
        ..point_mark(id, meshslam_wire::MarkKind::Goal, x_m, y_m)
    }
}

fn near(a: (f64, f64), b: (f64, f64), within_m: f64) -> bool {
    (a.0 - b.0).hypot(a.1 - b.1) <= within_m
}

/// 1.5 m straight ahead of where robot 1 of the synthetic drive starts: free and seen.
const AHEAD_M: (f32, f32) = (1.5, 0.0);

#[test]
fn a_goal_mark_drives_the_robot_there_exactly_like_the_operators_goto() {
    // The operator's GoTo (no global map: taken in the local frame)...
    let mut by_command = Rig::new();
    by_command.command(MissionCommand::GoTo {
        x_m: AHEAD_M.0,
        y_m: AHEAD_M.1,
    });
    assert_eq!(by_command.n.mode(by_command.now_ns), Mode::GoingTo);
    // A go-to point carries no goal mark in status (the master tells them apart).
    assert_eq!(by_command.n.goal_mark(by_command.now_ns), None);
    let steps_command = by_command.run_to_arrival(30, None);
    // ... and a goal mark for this robot at the same point.
    let mut by_mark = Rig::new();
    assert_eq!(by_mark.n.mode(by_mark.now_ns), Mode::Idle);
    // Goals for another robot are not acted on, nor one for nobody without a master to
    // hand it out (a lone node: no task split).
    by_mark.mark(&goal_for(2, 6, AHEAD_M.0, AHEAD_M.1));
    by_mark.mark(&point_mark(8, meshslam_wire::MarkKind::Goal, 1.0, 1.0));
    assert_eq!(by_mark.n.mode(by_mark.now_ns), Mode::Idle);
    assert_eq!(by_mark.n.marks().goal(), None);
    assert_eq!(by_mark.n.marks().counters().goals_unassigned, 1);
    by_mark.mark(&goal_for(1, 7, AHEAD_M.0, AHEAD_M.1));
    assert_eq!(by_mark.n.mode(by_mark.now_ns), Mode::GoingTo);
    assert_eq!(by_mark.n.marks().goal(), Some(7));
    let steps_mark = by_mark.run_to_arrival(30, None);
    eprintln!(
        "goal mark: arrived {:.1} s after it was placed, {:?} in the local frame",
        steps_mark as f64 * 1e-9 * STEP_NS as f64,
        by_mark.local_xy()
    );
    // The same mode, the same plans, the same drive: the very same run.
    assert_eq!(steps_mark, steps_command);
    assert_eq!(
        by_mark.drive.world_from_robot(),
        by_command.drive.world_from_robot()
    );
    let goal = (f64::from(AHEAD_M.0), f64::from(AHEAD_M.1));
    assert!(
        near(by_mark.local_xy(), goal, 0.5),
        "{:?}",
        by_mark.local_xy()
    );
    // Arrived: it stops and holds the point, still going-to (as after a GoTo); the
    // console's unchanged republication starts nothing.
    for _ in 0..20 {
        assert_eq!(by_mark.step(None), Motion::Stop);
    }
    by_mark.mark(&goal_for(1, 7, AHEAD_M.0, AHEAD_M.1));
    assert_eq!(
        by_mark.n.autonomy().state(),
        autonomy::AutonomyState::Arrived
    );
    assert_eq!(by_mark.n.mode(by_mark.now_ns), Mode::GoingTo);
    assert_eq!(by_mark.n.goal_mark(by_mark.now_ns), Some(7));
    let c = by_mark.n.marks().counters();
    assert_eq!((c.goals_taken, c.goals_started), (1, 1));
    assert_eq!(by_mark.n.counters().commands_applied, 0);
    // An operator's go-to takes over: going to a point, no longer to the mark.
    by_mark.command(MissionCommand::GoTo { x_m: 0.0, y_m: 0.0 });
    assert_eq!(by_mark.n.mode(by_mark.now_ns), Mode::GoingTo);
    assert_eq!(by_mark.n.goal_mark(by_mark.now_ns), None);
}

#[test]
fn removing_the_goal_mark_on_the_way_returns_the_robot_to_exploring() {
    let mut rig = Rig::new();
    rig.mark(&goal_for(1, 7, AHEAD_M.0, AHEAD_M.1));
    rig.run_s(1, None);
    assert_eq!(rig.n.autonomy().state(), autonomy::AutonomyState::Following);
    let mut gone = goal_for(1, 7, AHEAD_M.0, AHEAD_M.1);
    gone.removed = true;
    rig.mark(&gone);
    assert_eq!(rig.n.mode(rig.now_ns), Mode::Exploring);
    assert_eq!(rig.n.autonomy().mode(), RobotMode::Explore);
    assert_eq!(rig.n.marks().counters().goals_withdrawn, 1);
    // A goal moved is a new instruction; a later operator command wins over it, and the
    // mark's removal after that changes nothing.
    rig.mark(&goal_for(1, 9, AHEAD_M.0, AHEAD_M.1));
    rig.mark(&goal_for(1, 9, 1.0, 0.0));
    assert_eq!(
        rig.n.autonomy().mode(),
        RobotMode::GoTo { x_m: 1.0, y_m: 0.0 }
    );
    assert_eq!(rig.n.marks().counters().goals_taken, 3);
    rig.command(MissionCommand::Pause);
    let mut gone = goal_for(1, 9, 1.0, 0.0);
    gone.removed = true;
    rig.mark(&gone);
    assert_eq!(rig.n.mode(rig.now_ns), Mode::Paused);
    assert_eq!(rig.n.marks().counters().goals_overridden, 1);
    assert_eq!(rig.n.marks().counters().goals_withdrawn, 1);
    // An e-stopped robot does not take a goal, and stays still after the clear.
    rig.command(MissionCommand::EStop);
    rig.mark(&goal_for(1, 10, AHEAD_M.0, AHEAD_M.1));
    assert_eq!(rig.n.mode(rig.now_ns), Mode::EStopped);
    assert_eq!(rig.n.marks().counters().goals_refused, 1);
    rig.command(MissionCommand::ClearEStop);
    assert_eq!(rig.step(None), Motion::Stop);
}

#[test]
fn a_home_mark_is_where_return_home_goes_and_the_nearest_dock_wins() {
    use meshslam_wire::MarkKind;
    let mut rig = Rig::new();
    // No home mark: home is the local origin, where the robot stands (arrived at once).
    rig.command(MissionCommand::ReturnHome);
    rig.step(None);
    assert_eq!(rig.n.autonomy().state(), autonomy::AutonomyState::Arrived);
    assert_eq!(
        rig.n.marks().return_target(),
        Some(marks::ReturnTarget::Origin)
    );
    // A home mark 1.5 m ahead: the robot plans for it (although it had arrived) and
    // drives there.
    rig.mark(&point_mark(3, MarkKind::Home, AHEAD_M.0, AHEAD_M.1));
    rig.run_to_arrival(30, None);
    let home = (f64::from(AHEAD_M.0), f64::from(AHEAD_M.1));
    assert!(near(rig.local_xy(), home, 0.5), "{:?}", rig.local_xy());
    assert_eq!(
        rig.n.marks().return_target(),
        Some(marks::ReturnTarget::Home(3))
    );
    // A newer home mark behind the start replaces it (the robot stands on the old one),
    // and of that home and two docks the dock 1 m back is the nearest: it goes there.
    rig.mark(&point_mark(4, MarkKind::Dock, 0.5, 0.0));
    rig.mark(&point_mark(5, MarkKind::Dock, 3.0, 3.0));
    rig.mark(&point_mark(6, MarkKind::Home, -0.5, 0.0));
    // A dock for another robot does not count.
    let mut theirs = point_mark(7, MarkKind::Dock, 1.4, 0.0);
    theirs.for_robot = Some(RobotId(2));
    rig.mark(&theirs);
    rig.run_s(1, None);
    assert_eq!(
        rig.n.marks().return_target(),
        Some(marks::ReturnTarget::Dock(4))
    );
    let end = rig.n.autonomy().path_m().and_then(|p| p.last().copied());
    assert!(end.is_some_and(|e| near(e, (0.5, 0.0), 0.15)), "{end:?}");
    let c = rig.n.marks().counters();
    assert_eq!((c.returns_to_marks, c.returns_to_origin), (2, 1));
}

#[test]
fn global_frame_goal_and_home_marks_wait_for_global_from_local() {
    use meshslam_wire::MarkKind;
    // The local frame sits 1 m along x in the global one.
    let g = Pose2::new(1.0, 0.0, 0.0);
    let mut rig = Rig::new();
    let mut home = point_mark(3, MarkKind::Home, 2.5, 0.0);
    home.frame = Frame::Global;
    rig.mark(&home);
    rig.command(MissionCommand::ReturnHome);
    rig.step(None);
    // Not placeable: home is the origin for now (where it stands: arrived at once).
    assert_eq!(
        rig.n.marks().return_target(),
        Some(marks::ReturnTarget::Origin)
    );
    assert_eq!(rig.n.marks().counters().home_pending_global, 1);
    rig.run_s(1, Some(g));
    assert_eq!(
        rig.n.marks().return_target(),
        Some(marks::ReturnTarget::Home(3))
    );
    assert_eq!(rig.n.marks().counters().home_pending_global, 0);
    let end = rig.n.autonomy().path_m().and_then(|p| p.last().copied());
    assert!(end.is_some_and(|e| near(e, (1.5, 0.0), 0.15)), "{end:?}");
    // A global-frame goal waits too, then starts as a go-to to its local point.
    rig.command(MissionCommand::Pause);
    let mut goal = goal_for(1, 7, 2.0, 0.0);
    goal.frame = Frame::Global;
    rig.mark(&goal);
    assert_eq!(rig.step(None), Motion::Stop);
    assert_eq!(rig.n.mode(rig.now_ns), Mode::Paused);
    assert_eq!(rig.n.marks().counters().goal_pending_global, 1);
    rig.step(Some(g));
    assert_eq!(rig.n.mode(rig.now_ns), Mode::GoingTo);
    let to = rig.n.autonomy().mode();
    assert!(
        matches!(to, RobotMode::GoTo { x_m, y_m } if near((x_m, y_m), (1.0, 0.0), 1e-9)),
        "{to:?}"
    );
    let c = rig.n.marks().counters();
    assert_eq!((c.goal_pending_global, c.goals_started), (0, 1));
}
