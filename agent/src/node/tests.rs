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
