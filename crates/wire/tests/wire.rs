//! Integration tests of the wire protocol: property round-trips for every message, a
//! decoder fuzz (random and mutated byte strings), envelope checks across every kind.

// Helpers outside `#[test]` functions (strategies, sample builders) may unwrap: a failure
// there is a test failure, which is what it should be.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::f32::consts::PI;

use meshslam_wire::msg::sensor::MAX_RANGE_STEPS;
use meshslam_wire::*;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------- strategies

fn finite() -> impl Strategy<Value = f32> {
    prop_oneof![
        prop::num::f32::NORMAL,
        Just(0.0f32),
        Just(-0.0f32),
        -1e4f32..1e4f32,
        prop::num::f32::SUBNORMAL,
    ]
}

fn node_id() -> impl Strategy<Value = NodeId> {
    prop_oneof![
        any::<u16>().prop_map(|i| NodeId::Robot(RobotId(i))),
        any::<u16>().prop_map(NodeId::Relay),
        any::<u16>().prop_map(NodeId::Console),
        Just(NodeId::Simulator),
    ]
}

fn laser_scan() -> impl Strategy<Value = LaserScan> {
    (
        -3.1f32..3.1,
        1e-4f32..6.2,
        any::<bool>(),
        0.05f32..500.0,
        prop::collection::vec(any::<f32>(), 1..600),
    )
        .prop_map(|(angle_min, span, ccw, range_max, ranges)| {
            let inc = span / ranges.len() as f32 * if ccw { 1.0 } else { -1.0 };
            LaserScan::from_ranges_m(angle_min, inc, range_max, &ranges).unwrap()
        })
}

fn odometry() -> impl Strategy<Value = Odometry> {
    (finite(), finite(), finite(), finite(), finite()).prop_map(|(x, y, t, v, w)| Odometry {
        x_m: x,
        y_m: y,
        theta_rad: t,
        v_mps: v,
        omega_radps: w,
    })
}

fn gyro() -> impl Strategy<Value = Gyro> {
    finite().prop_map(|w| Gyro { yaw_rate_radps: w })
}

fn sonar() -> impl Strategy<Value = Sonar> {
    let mount = (finite(), finite(), finite()).prop_map(|(x, y, t)| msg::sensor::SonarMount {
        x_m: x,
        y_m: y,
        theta_rad: t,
    });
    (
        0.1f32..65.0,
        0.0f32..3.0,
        0usize..=64,
        any::<bool>(),
        prop::collection::vec(mount, 64),
    )
        .prop_flat_map(|(range_max, width, n, ring, mounts)| {
            let layout = if ring {
                SonarLayout::Ring {
                    count: n as u16,
                    radius_m: 0.2,
                    first_rad: -1.0,
                    spacing_rad: 2.0 * PI / 16.0,
                }
            } else {
                SonarLayout::Explicit(mounts[..n].to_vec())
            };
            let max_mm = (range_max * 1000.0) as u16;
            prop::collection::vec(0..=max_mm, n).prop_map(move |ranges_mm| Sonar {
                range_max_m: range_max,
                beam_width_rad: width,
                layout: layout.clone(),
                ranges_mm,
            })
        })
}

/// `L Lᵀ` of a random lower-triangular `n x n`, as its row-major upper triangle.
fn covariance_upper(n: usize) -> impl Strategy<Value = Vec<f32>> {
    prop::collection::vec(-3.0f64..3.0, n * n).prop_map(move |l| {
        let at = |i: usize, j: usize| if j <= i { l[i * n + j] } else { 0.0 };
        let mut out = Vec::new();
        for i in 0..n {
            for j in i..n {
                out.push((0..n).map(|k| at(i, k) * at(j, k)).sum::<f64>() as f32);
            }
        }
        out
    })
}

fn frame() -> impl Strategy<Value = Frame> {
    prop_oneof![Just(Frame::Local), Just(Frame::Global)]
}

fn pose_estimate() -> impl Strategy<Value = PoseEstimate> {
    (finite(), finite(), finite(), covariance_upper(3), frame()).prop_map(|(x, y, t, c, f)| {
        PoseEstimate {
            x_m: x,
            y_m: y,
            theta_rad: t,
            covariance: c.try_into().unwrap(),
            frame: f,
        }
    })
}

fn submap() -> impl Strategy<Value = Submap> {
    (
        1u32..60,
        1u32..60,
        0.01f32..1.0,
        finite(),
        finite(),
        any::<u64>(),
    )
        .prop_map(|(w, h, res, ax, ay, seed)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // Mostly unknown with some structure, like a real grid.
            let cells = (0..w * h)
                .map(|_| {
                    if rng.random_bool(0.6) {
                        0
                    } else {
                        rng.random()
                    }
                })
                .collect();
            let geometry = SubmapGeometry {
                anchor_x_m: ax,
                anchor_y_m: ay,
                anchor_theta_rad: 0.5,
                origin_x_m: -1.0,
                origin_y_m: -1.5,
                resolution_m: res,
                width: w,
                height: h,
            };
            let id = SubmapId {
                robot: RobotId((seed % 7) as u16),
                seq: (seed >> 8) as u32,
            };
            Submap::new(id, geometry, cells).unwrap()
        })
}

fn submap_chunks() -> impl Strategy<Value = (Submap, Vec<SubmapChunk>)> {
    (submap(), 1usize..2000).prop_map(|(sm, size)| {
        let chunks = split(&sm, size).unwrap();
        (sm, chunks)
    })
}

fn status() -> impl Strategy<Value = Status> {
    let mode = prop::sample::select(vec![
        Mode::Idle,
        Mode::Exploring,
        Mode::Paused,
        Mode::ReturningHome,
        Mode::GoingTo,
        Mode::Teleop,
        Mode::EStopped,
        Mode::Fault,
    ]);
    let link =
        (node_id(), -120f32..0.0, 0f32..=1.0, any::<bool>()).prop_map(|(peer, rssi, loss, up)| {
            LinkSummary {
                peer,
                rssi_dbm: rssi,
                loss,
                up,
            }
        });
    (
        0f32..=100.0,
        mode,
        prop::option::of(any::<u32>()),
        any::<bool>(),
        any::<bool>(),
        prop::option::of((any::<u64>(), any::<[u8; 32]>())),
        prop::collection::vec(link, 0..=64),
    )
        .prop_map(
            |(battery, mode, goal_mark, master, relay, map, links)| Status {
                battery_pct: battery,
                mode,
                goal_mark,
                role: if master {
                    RobotRole::Master
                } else {
                    RobotRole::Follower
                },
                carries_relay: relay,
                map: map.map(|(version, digest)| MapVersion { version, digest }),
                link_summary: links,
            },
        )
}

fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        (-10f32..=10.0, -10f32..=10.0, any::<u64>()).prop_map(|(v, w, e)| Command::Teleop {
            v_mps: v,
            omega_radps: w,
            expires_at_ns: e
        }),
        Just(Command::Mission(MissionCommand::Explore)),
        Just(Command::Mission(MissionCommand::Pause)),
        Just(Command::Mission(MissionCommand::ReturnHome)),
        Just(Command::Mission(MissionCommand::EStop)),
        Just(Command::Mission(MissionCommand::ClearEStop)),
        (finite(), finite())
            .prop_map(|(x, y)| Command::Mission(MissionCommand::GoTo { x_m: x, y_m: y })),
    ]
}

fn link_quality() -> impl Strategy<Value = LinkQuality> {
    (
        node_id(),
        node_id(),
        finite(),
        0f32..=1.0,
        0f32..1e4,
        0f32..1e6,
        any::<bool>(),
    )
        .prop_filter("a link joins two nodes", |(a, b, ..)| a != b)
        .prop_map(|(a, b, rssi, loss, lat, rate, up)| LinkQuality {
            a,
            b,
            rssi_dbm: rssi,
            loss,
            latency_ms: lat,
            rate_kbps: rate,
            up,
        })
}

fn object_of_interest() -> impl Strategy<Value = ObjectOfInterest> {
    let kind = prop::sample::select(vec![
        OoiKind::Victim,
        OoiKind::Hazard,
        OoiKind::Fire,
        OoiKind::Gas,
        OoiKind::BlockedPassage,
        OoiKind::Other,
    ]);
    let status = prop::sample::select(vec![
        OoiStatus::Unconfirmed,
        OoiStatus::Confirmed,
        OoiStatus::Resolved,
    ]);
    (
        (
            any::<u32>(),
            any::<u16>(),
            finite(),
            finite(),
            covariance_upper(2),
        ),
        (
            frame(),
            kind,
            status,
            0f32..=1.0,
            any::<u64>(),
            "\\PC{0,60}",
        ),
    )
        .prop_map(
            |((id, robot, x, y, c), (frame, kind, status, conf, seen, note))| ObjectOfInterest {
                id,
                robot: RobotId(robot),
                x_m: x,
                y_m: y,
                covariance: c.try_into().unwrap(),
                frame,
                kind,
                status,
                confidence: conf,
                first_seen_ns: seen,
                note,
            },
        )
}

fn relay_telemetry() -> impl Strategy<Value = RelayTelemetry> {
    let whatami = prop::sample::select(vec![WhatAmI::Router, WhatAmI::Peer, WhatAmI::Client]);
    let neighbour = (
        "[0-9a-f]{1,32}",
        whatami,
        any::<u64>(),
        any::<u64>(),
        any::<u64>(),
    )
        .prop_map(|(zid, whatami, bi, bo, seen)| Neighbour {
            zid,
            whatami,
            bytes_in: bi,
            bytes_out: bo,
            last_seen_ns: seen,
        });
    (
        "[0-9a-f]{1,32}",
        any::<u64>(),
        prop::collection::vec(neighbour, 0..=128),
    )
        .prop_map(|(zid, up, neighbours)| RelayTelemetry {
            zid,
            uptime_ns: up,
            neighbours,
        })
}

// ---------------------------------------------------------------- round trips

fn round_trip<P: Message + PartialEq + std::fmt::Debug + Clone>(
    sender: NodeId,
    seq: u64,
    stamp_ns: u64,
    payload: P,
) -> Result<(), TestCaseError> {
    let env = Envelope::new(sender, seq, stamp_ns, payload);
    let bytes = encode(&env).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert!(bytes.len() <= MAX_MESSAGE_BYTES);
    prop_assert_eq!(decode::<P>(&bytes), Ok(env.clone()));
    prop_assert_eq!(peek_header(&bytes), Ok(env.header()));
    let (header, any) = decode_any(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(header, env.header());
    prop_assert_eq!(any.kind(), P::KIND);
    prop_assert_eq!(decode_cobs::<P>(&encode_cobs(&env).unwrap()), Ok(env));
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 200,
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::Direct("tests/wire.proptest-regressions"),
        )),
        ..ProptestConfig::default()
    })]

    #[test]
    fn scan_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in laser_scan()) {
        // The quantised ranges stay within 2 varint bytes and the constructor's contract.
        prop_assert!(p.ranges.iter().all(|&r| r <= MAX_RANGE_STEPS));
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn odometry_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in odometry()) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn gyro_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in gyro()) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn sonar_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in sonar()) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn pose_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in pose_estimate()) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn submap_chunks_round_trip_and_reassemble(
        s in node_id(), q in any::<u64>(), t in any::<u64>(), (sm, chunks) in submap_chunks()
    ) {
        for c in &chunks {
            round_trip(s, q, t, c.clone())?;
        }
        prop_assert_eq!(reassemble(&chunks), Ok(sm));
    }

    #[test]
    fn status_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in status()) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn command_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in command()) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn link_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in link_quality()) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn ooi_round_trips(s in node_id(), q in any::<u64>(), t in any::<u64>(), p in object_of_interest()) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn relay_telemetry_round_trips(
        s in node_id(), q in any::<u64>(), t in any::<u64>(), p in relay_telemetry()
    ) {
        round_trip(s, q, t, p)?;
    }

    #[test]
    fn keys_round_trip(
        mission in "[A-Za-z0-9_-]{1,64}", robot in any::<u16>(), seq in any::<u32>(),
        a in node_id(), b in node_id(), topic in prop::sample::select(keys::Topic::ALL.to_vec())
    ) {
        let m = MissionId::new(mission).unwrap();
        let r = RobotId(robot);
        for key in [
            keys::robot(&m, r, topic),
            keys::submap(&m, r, seq),
            keys::link(&m, a, b),
            keys::alive(&m, a),
            keys::ooi(&m, r, seq),
            keys::relay_telemetry(&m, robot),
            keys::global_map(&m),
            keys::global_map_tile(&m, i32::from(robot) - 30_000, -i32::from(robot)),
            keys::mark(&m, seq),
            keys::bus_sensors(&m, r),
            keys::bus_motion(&m, r),
            keys::constraint_decision(&m),
            keys::constraint_list(&m),
            keys::frontier_assignment(&m),
            keys::landmark_map(&m, r),
            keys::submap_index(&m, r),
            keys::submap_request(&m, r),
        ] {
            let parsed = keys::parse(&key).unwrap();
            prop_assert_eq!(parsed.to_key(), key);
            prop_assert_eq!(parsed.mission(), &m);
        }
        prop_assert_eq!(keys::parse_alive(&keys::alive(&m, b)), Ok((m.clone(), b)));
    }
}

// ---------------------------------------------------------------- envelope checks, every kind

/// One valid encoding of every message kind.
fn sample_encodings() -> Vec<(MessageKind, Vec<u8>)> {
    let s = NodeId::Robot(RobotId(3));
    let t = 1_765_650_000_123_456_789;
    let chunk = split(&samples::submap_10k(), msg::submap::MAX_CHUNK_CELL_BYTES)
        .unwrap()
        .remove(0);
    let out = vec![
        encode(&Envelope::new(s, 1, t, samples::laser_scan_181())),
        encode(&Envelope::new(s, 2, t, samples::odometry())),
        encode(&Envelope::new(s, 3, t, samples::gyro())),
        encode(&Envelope::new(s, 4, t, samples::sonar_ring_16())),
        encode(&Envelope::new(s, 5, t, samples::pose_estimate())),
        encode(&Envelope::new(s, 6, t, chunk)),
        encode(&Envelope::new(s, 7, t, samples::status())),
        encode(&Envelope::new(NodeId::Console(1), 8, t, samples::teleop())),
        encode(&Envelope::new(
            NodeId::Simulator,
            9,
            t,
            samples::link_quality(),
        )),
        encode(&Envelope::new(s, 10, t, samples::object_of_interest())),
        encode(&Envelope::new(
            NodeId::Relay(1),
            11,
            t,
            samples::relay_telemetry(),
        )),
        encode(&Envelope::new(s, 12, t, samples::global_map_summary())),
        encode(&Envelope::new(s, 13, t, samples::global_map_tile())),
        encode(&Envelope::new(
            NodeId::Console(1),
            14,
            t,
            samples::map_mark(),
        )),
        encode(&Envelope::new(
            NodeId::Simulator,
            15,
            t,
            samples::sensor_frame(),
        )),
        encode(&Envelope::new(s, 16, t, samples::motion_request())),
        encode(&Envelope::new(s, 17, t, samples::submap_index())),
        encode(&Envelope::new(s, 18, t, samples::submap_request())),
        encode(&Envelope::new(
            NodeId::Console(1),
            19,
            t,
            samples::constraint_decision(),
        )),
        encode(&Envelope::new(s, 20, t, samples::constraint_list())),
        encode(&Envelope::new(s, 24, t, samples::frontier_assignment())),
        encode(&Envelope::new(s, 21, t, samples::landmark_map())),
    ];
    let out: Vec<Vec<u8>> = out.into_iter().map(Result::unwrap).collect();
    MessageKind::ALL.into_iter().zip(out).collect()
}

/// `decode::<P>` for the kind given at run time.
fn decode_as(kind: MessageKind, bytes: &[u8]) -> Result<(), WireError> {
    match kind {
        MessageKind::LaserScan => decode::<LaserScan>(bytes).map(drop),
        MessageKind::Odometry => decode::<Odometry>(bytes).map(drop),
        MessageKind::Gyro => decode::<Gyro>(bytes).map(drop),
        MessageKind::Sonar => decode::<Sonar>(bytes).map(drop),
        MessageKind::PoseEstimate => decode::<PoseEstimate>(bytes).map(drop),
        MessageKind::SubmapChunk => decode::<SubmapChunk>(bytes).map(drop),
        MessageKind::Status => decode::<Status>(bytes).map(drop),
        MessageKind::Command => decode::<Command>(bytes).map(drop),
        MessageKind::LinkQuality => decode::<LinkQuality>(bytes).map(drop),
        MessageKind::ObjectOfInterest => decode::<ObjectOfInterest>(bytes).map(drop),
        MessageKind::RelayTelemetry => decode::<RelayTelemetry>(bytes).map(drop),
        MessageKind::GlobalMapSummary => decode::<GlobalMapSummary>(bytes).map(drop),
        MessageKind::GlobalMapTile => decode::<GlobalMapTile>(bytes).map(drop),
        MessageKind::MapMark => decode::<MapMark>(bytes).map(drop),
        MessageKind::SensorFrame => decode::<SensorFrame>(bytes).map(drop),
        MessageKind::MotionRequest => decode::<MotionRequest>(bytes).map(drop),
        MessageKind::SubmapIndex => decode::<SubmapIndex>(bytes).map(drop),
        MessageKind::SubmapRequest => decode::<SubmapRequest>(bytes).map(drop),
        MessageKind::ConstraintDecision => decode::<ConstraintDecision>(bytes).map(drop),
        MessageKind::ConstraintList => decode::<ConstraintList>(bytes).map(drop),
        MessageKind::FrontierAssignment => decode::<FrontierAssignment>(bytes).map(drop),
        MessageKind::LandmarkMap => decode::<LandmarkMap>(bytes).map(drop),
    }
}

#[test]
fn every_kind_rejects_trailing_bytes_versions_and_wrong_kinds() {
    let encodings = sample_encodings();
    assert_eq!(encodings.len(), MessageKind::ALL.len());
    for (kind, bytes) in &encodings {
        assert_eq!(peek_header(bytes).unwrap().kind, *kind);
        decode_as(*kind, bytes).unwrap();

        let mut trailing = bytes.clone();
        trailing.push(0x2a);
        assert_eq!(
            decode_as(*kind, &trailing),
            Err(WireError::TrailingBytes(1)),
            "{kind:?}"
        );
        assert!(matches!(
            decode_any(&trailing),
            Err(WireError::TrailingBytes(1))
        ));

        // The previous version (before the finished sub-maps' exact form) and the next one.
        for v in [4u8, 6] {
            let mut other = bytes.clone();
            other[0] = v;
            assert_eq!(
                decode_as(*kind, &other),
                Err(WireError::UnknownVersion(u16::from(v))),
                "{kind:?}"
            );
        }

        let mut oversize = bytes.clone();
        oversize.resize(MAX_MESSAGE_BYTES + 1, 0);
        assert!(matches!(
            decode_as(*kind, &oversize),
            Err(WireError::Oversize { .. })
        ));

        for other in MessageKind::ALL {
            if other != *kind {
                assert_eq!(
                    decode_as(other, bytes),
                    Err(WireError::WrongKind {
                        expected: other,
                        found: *kind
                    })
                );
            }
        }
    }
}

#[test]
fn typical_messages_stay_small() {
    // Guards the compact representations documented in docs/wire.md.
    let sizes: Vec<(MessageKind, usize)> = sample_encodings()
        .into_iter()
        .map(|(k, b)| (k, b.len()))
        .collect();
    let size = |k: MessageKind| sizes.iter().find(|(kk, _)| *kk == k).unwrap().1;
    assert!(size(MessageKind::LaserScan) <= 181 * 2 + 40, "{sizes:?}");
    assert!(size(MessageKind::Odometry) <= 40, "{sizes:?}");
    assert!(size(MessageKind::PoseEstimate) <= 60, "{sizes:?}");
    // 10 000 cells, half unknown, half with noisy log-odds, compress at least 3.3x.
    assert!(size(MessageKind::SubmapChunk) <= 3_000, "{sizes:?}");
}

// ---------------------------------------------------------------- fuzz

/// Every decoder on one input: never panics; anything accepted is a valid value that
/// re-encodes and decodes to itself.
fn decode_everything(bytes: &[u8]) -> usize {
    let mut accepted = 0;
    let _ = peek_header(bytes);
    if let Ok((header, any)) = decode_any(bytes) {
        accepted += 1;
        assert_eq!(header.kind, any.kind());
        let again = reencode(header, &any);
        assert_eq!(decode_any(&again).unwrap(), (header, any));
    }
    for kind in MessageKind::ALL {
        let _ = decode_as(kind, bytes);
    }
    let _ = decode_cobs::<LaserScan>(bytes);
    let _ = keys::parse(&String::from_utf8_lossy(bytes));
    accepted
}

fn reencode(h: Header, any: &AnyMessage) -> Vec<u8> {
    fn enc<P: Message + Clone>(h: Header, p: &P) -> Vec<u8> {
        encode(&Envelope::new(h.sender, h.seq, h.stamp_ns, p.clone())).unwrap()
    }
    match any {
        AnyMessage::LaserScan(p) => enc(h, p),
        AnyMessage::Odometry(p) => enc(h, p),
        AnyMessage::Gyro(p) => enc(h, p),
        AnyMessage::Sonar(p) => enc(h, p),
        AnyMessage::PoseEstimate(p) => enc(h, p),
        AnyMessage::SubmapChunk(p) => enc(h, p),
        AnyMessage::Status(p) => enc(h, p),
        AnyMessage::Command(p) => enc(h, p),
        AnyMessage::LinkQuality(p) => enc(h, p),
        AnyMessage::ObjectOfInterest(p) => enc(h, p),
        AnyMessage::RelayTelemetry(p) => enc(h, p),
        AnyMessage::GlobalMapSummary(p) => enc(h, p),
        AnyMessage::GlobalMapTile(p) => enc(h, p),
        AnyMessage::MapMark(p) => enc(h, p),
        AnyMessage::SensorFrame(p) => enc(h, p),
        AnyMessage::MotionRequest(p) => enc(h, p),
        AnyMessage::SubmapIndex(p) => enc(h, p),
        AnyMessage::SubmapRequest(p) => enc(h, p),
        AnyMessage::ConstraintDecision(p) => enc(h, p),
        AnyMessage::ConstraintList(p) => enc(h, p),
        AnyMessage::FrontierAssignment(p) => enc(h, p),
        AnyMessage::LandmarkMap(p) => enc(h, p),
    }
}

const FUZZ_CASES: usize = 100_000;

#[test]
fn random_bytes_never_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_0001);
    let mut accepted = 0;
    for i in 0..FUZZ_CASES {
        let len = rng.random_range(0..if i % 100 == 0 { 4096 } else { 200 });
        let mut bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        // Half the inputs get a valid version and kind so the payload decoders are reached.
        if i % 2 == 0 && bytes.len() >= 2 {
            bytes[0] = 1;
            bytes[1] = rng.random_range(1..=MessageKind::ALL.len() as u8);
        }
        accepted += decode_everything(&bytes);
        // Zero-free strings reach the COBS decoder itself.
        let zero_free: Vec<u8> = bytes.iter().map(|&b| b.max(1)).collect();
        let _ = decode_cobs::<Odometry>(&zero_free);
    }
    // Random bytes that happen to be a valid tiny message (e.g. a gyro) are fine; most
    // must be rejected.
    assert!(
        accepted < FUZZ_CASES / 10,
        "{accepted} random inputs accepted"
    );
}

#[test]
fn mutated_encodings_never_panic() {
    let encodings = sample_encodings();
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_0002);
    let (mut accepted, mut rejected) = (0usize, 0usize);
    for i in 0..FUZZ_CASES {
        let (_, base) = &encodings[i % encodings.len()];
        let mut m = base.clone();
        match rng.random_range(0..7) {
            0 => {
                for _ in 0..rng.random_range(1..=8) {
                    let at = rng.random_range(0..m.len());
                    m[at] ^= 1 << rng.random_range(0..8);
                }
            }
            1 => m.truncate(rng.random_range(0..m.len())),
            2 => m.extend((0..rng.random_range(1..64)).map(|_| rng.random::<u8>())),
            3 => {
                let (_, other) = &encodings[rng.random_range(0..encodings.len())];
                let cut_a = rng.random_range(0..=m.len());
                let cut_b = rng.random_range(0..=other.len());
                m.truncate(cut_a);
                m.extend_from_slice(&other[cut_b..]);
            }
            4 => {
                let at = rng.random_range(0..=m.len());
                m.insert(at, rng.random());
            }
            5 => {
                let at = rng.random_range(0..m.len());
                m.remove(at);
            }
            _ => {
                // A run of 0xff: overlong varints and huge lengths.
                let at = rng.random_range(0..m.len());
                let end = (at + rng.random_range(1..12)).min(m.len());
                m[at..end].fill(0xff);
            }
        }
        let n = decode_everything(&m);
        accepted += n;
        rejected += 1 - n;
    }
    assert!(
        rejected > FUZZ_CASES / 2,
        "only {rejected} mutations rejected"
    );
    assert!(
        accepted > 0,
        "no mutation survived: the test is not reaching valid values"
    );
}

#[test]
fn mutated_chunks_never_reassemble_wrongly() {
    let sm = samples::submap_10k();
    let chunks = split(&sm, 300).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_0003);
    let mut rejected = 0;
    for _ in 0..2_000 {
        let mut cs = chunks.clone();
        let i = rng.random_range(0..cs.len());
        let at = rng.random_range(0..cs[i].cells.len());
        cs[i].cells[at] ^= 1 << rng.random_range(0..8);
        // A corrupted cell stream fails to inflate or fails the hash: never a silently
        // different sub-map. (A flip in DEFLATE's final padding bits changes nothing and
        // rightly gives back the same sub-map.)
        match reassemble(&cs) {
            Ok(got) => assert_eq!(got, sm),
            Err(_) => rejected += 1,
        }
    }
    assert!(rejected > 1_900, "{rejected}");
}

// ---------------------------------------------------------------- real scans

/// `MESHSLAM_DATASETS`, else `<workspace root>/../shared/datasets` (the workspace root is
/// the ancestor of this crate holding `Cargo.lock`); `None` when the folder is missing.
fn datasets_dir() -> Option<std::path::PathBuf> {
    if let Some(dir) = std::env::var_os("MESHSLAM_DATASETS") {
        let dir = std::path::PathBuf::from(dir);
        return dir.is_dir().then_some(dir);
    }
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest
        .ancestors()
        .find(|d| d.join("Cargo.lock").is_file())?;
    let dir = root.join("../shared/datasets");
    dir.is_dir().then_some(dir)
}

/// `(num_beams, ranges_m)` of every `FLASER` line of a CARMEN log.
fn carmen_flaser(text: &str) -> Vec<Vec<f32>> {
    text.lines()
        .filter_map(|line| line.strip_prefix("FLASER "))
        .map(|rest| {
            let mut fields = rest.split_ascii_whitespace();
            let n: usize = fields.next().unwrap().parse().unwrap();
            fields.take(n).map(|r| r.parse().unwrap()).collect()
        })
        .collect()
}

/// Every scan of a real log through the wire: ranges come back within half a step,
/// "no return" readings (SICK's 81.83 / 81.91 m) come back as no return. Returns the
/// mean envelope size.
fn check_real_scans(name: &str, scans: &[Vec<f32>], angle_min_rad: f32, inc_rad: f32) -> f64 {
    const RANGE_MAX_M: f32 = 81.0;
    assert!(!scans.is_empty(), "{name}: no FLASER lines");
    let mut total_bytes = 0usize;
    let mut no_return = 0usize;
    let mut worst_err_m = 0f32;
    for (i, ranges) in scans.iter().enumerate() {
        let scan = LaserScan::from_ranges_m(angle_min_rad, inc_rad, RANGE_MAX_M, ranges).unwrap();
        let env = Envelope::new(
            NodeId::Robot(RobotId(1)),
            i as u64,
            i as u64 * 100_000_000,
            scan,
        );
        let bytes = encode(&env).unwrap();
        total_bytes += bytes.len();
        let back = decode::<LaserScan>(&bytes).unwrap().payload;
        for (b, &r) in ranges.iter().enumerate() {
            match back.range_m(b) {
                Some(got) => {
                    assert!(r < RANGE_MAX_M, "{name} scan {i} beam {b}: {r} m kept");
                    worst_err_m = worst_err_m.max((got - r).abs());
                }
                None => {
                    assert!(
                        r >= RANGE_MAX_M || r <= 0.0,
                        "{name} scan {i} beam {b}: {r} m lost"
                    );
                    no_return += 1;
                }
            }
        }
    }
    let step = RANGE_MAX_M / 16_383.0;
    assert!(
        worst_err_m <= step / 2.0 + 1e-4,
        "{name}: worst error {worst_err_m} m"
    );
    let mean = total_bytes as f64 / scans.len() as f64;
    println!(
        "{name}: {} scans of {} beams, mean envelope {mean:.1} bytes, {no_return} no-return \
         beams, worst quantisation error {:.2} mm",
        scans.len(),
        scans[0].len(),
        worst_err_m * 1000.0
    );
    mean
}

#[test]
fn real_scans_survive_the_wire() {
    let Some(dir) = datasets_dir() else {
        eprintln!(
            "SKIPPED real_scans_survive_the_wire: datasets folder not found \
                   (set MESHSLAM_DATASETS or put shared/datasets beside the repo)"
        );
        return;
    };
    let csail = dir.join("mit-csail/mit-csail.clf");
    let intel = dir.join("intel/intel.from-bag.log.gz");
    if !csail.is_file() || !intel.is_file() {
        eprintln!(
            "SKIPPED real_scans_survive_the_wire: {} or {} missing",
            csail.display(),
            intel.display()
        );
        return;
    }
    let text = std::fs::read_to_string(&csail).unwrap();
    let scans = carmen_flaser(&text);
    assert_eq!(scans.len(), 1988);
    let mean = check_real_scans("mit-csail", &scans, -PI / 2.0, 0.5f32.to_radians());
    // Delta coding: most of the 361 beams take one byte (measured 425 bytes).
    assert!(mean <= 361.0 * 1.3 + 40.0, "{mean}");

    let mut text = String::new();
    std::io::Read::read_to_string(
        &mut flate2::read::GzDecoder::new(std::fs::File::open(&intel).unwrap()),
        &mut text,
    )
    .unwrap();
    let scans = carmen_flaser(&text);
    assert_eq!(scans.len(), 13_631);
    let mean = check_real_scans("intel", &scans, -PI / 2.0, 1f32.to_radians());
    assert!(mean <= 180.0 * 1.3 + 40.0, "{mean}");
}

#[test]
fn global_map_tile_round_trips_and_rejects_tampering() {
    let tile = samples::global_map_tile();
    let cells = tile.decode_cells().unwrap();
    assert_eq!(cells.len(), 64 * 64);
    assert!(
        tile.cells.len() < 200,
        "a simple tile compresses well: {}",
        tile.cells.len()
    );
    let mut wrong_hash = tile.clone();
    wrong_hash.hash[0] ^= 1;
    assert!(wrong_hash.decode_cells().is_err());
    let mut bad_stream = tile.clone();
    bad_stream.cells.truncate(3);
    assert!(bad_stream.decode_cells().is_err());
    assert!(GlobalMapTile::new(1, 0, 0, 0.05, &[0u8; 10]).is_err());
    let mut out_of_range = cells.clone();
    out_of_range[5] = 101;
    let bad = GlobalMapTile::new(1, 0, 0, 0.05, &out_of_range).unwrap();
    assert!(bad.decode_cells().is_err());
}

// ---------------------------------------------------------------- replication DTOs

#[test]
fn replication_dtos_reject_unsorted_and_inconsistent_fields() {
    let s = NodeId::Robot(RobotId(2));
    let mut idx = samples::submap_index();
    assert!(idx.lists(SubmapId {
        robot: RobotId(3),
        seq: 14
    }));
    assert!(!idx.lists(SubmapId {
        robot: RobotId(3),
        seq: 12
    }));
    // Adjacent ranges must be one range.
    idx.held[2].ranges[1].first = 12;
    assert!(encode(&Envelope::new(s, 0, 0, idx.clone())).is_err());
    idx.held[2].ranges[1].first = 25;
    idx.held[2].ranges[1].last = 24;
    assert!(encode(&Envelope::new(s, 0, 0, idx.clone())).is_err());
    let mut idx = samples::submap_index();
    idx.held.swap(0, 1);
    assert!(encode(&Envelope::new(s, 0, 0, idx)).is_err());

    let mut req = samples::submap_request();
    req.wants.swap(0, 1);
    assert!(encode(&Envelope::new(s, 0, 0, req)).is_err());
    let mut req = samples::submap_request();
    req.wants[2].chunks = vec![3, 3];
    assert!(encode(&Envelope::new(s, 0, 0, req)).is_err());
    assert!(encode(&Envelope::new(s, 0, 0, SubmapRequest { wants: vec![] })).is_err());

    let mut d = samples::constraint_decision();
    std::mem::swap(&mut d.a, &mut d.b);
    assert!(encode(&Envelope::new(s, 0, 0, d)).is_err());
    let mut d = samples::constraint_decision();
    d.b.robot = d.a.robot;
    assert!(encode(&Envelope::new(s, 0, 0, d)).is_err());

    let list = samples::constraint_list();
    assert!(encode(&Envelope::new(s, 0, 0, list.clone())).is_ok());
    let mut l = list.clone();
    l.constraints.swap(0, 1);
    assert!(encode(&Envelope::new(s, 0, 0, l)).is_err(), "unsorted");
    let mut l = list.clone();
    l.constraints[1] = l.constraints[0];
    assert!(encode(&Envelope::new(s, 0, 0, l)).is_err(), "a pair twice");
    let mut l = list.clone();
    l.total = 1;
    assert!(
        encode(&Envelope::new(s, 0, 0, l)).is_err(),
        "total too small"
    );
    let mut l = list.clone();
    l.constraints[0].score = f32::NAN;
    assert!(encode(&Envelope::new(s, 0, 0, l)).is_err(), "score");
    let mut l = list;
    l.constraints[0].b.robot = l.constraints[0].a.robot;
    assert!(encode(&Envelope::new(s, 0, 0, l)).is_err(), "same robot");
}

// ---------------------------------------------------------------- frontier assignment

/// Valid assignments: robots drawn distinct, split into frontier goals / goal-mark goals
/// (distinct marks) / unreachable / unplaced.
fn frontier_assignment() -> impl Strategy<Value = FrontierAssignment> {
    (
        any::<u64>(),
        any::<[u8; 32]>(),
        any::<u16>(),
        any::<u64>(),
        1u32..=msg::assignment::MAX_ASSIGNMENT_VALID_MS,
        prop::collection::btree_map(
            any::<u16>(),
            (
                0u8..4,
                finite(),
                finite(),
                0f32..1e4,
                0f32..1e4,
                finite(),
                any::<bool>(),
            ),
            0..12,
        ),
    )
        .prop_map(|(version, digest, master, round, valid_for_ms, robots)| {
            let mut a = FrontierAssignment {
                version: MapVersion { version, digest },
                master: RobotId(master),
                round,
                valid_for_ms,
                frontiers: 0,
                goals: Vec::new(),
                unreachable: Vec::new(),
                unplaced: Vec::new(),
            };
            for (r, (which, x_m, y_m, path_cost_m, gain_m2, cost, shared)) in robots {
                match which {
                    0 => a.goals.push(AssignedGoal {
                        robot: RobotId(r),
                        x_m,
                        y_m,
                        path_cost_m,
                        gain_m2,
                        cost,
                        shared,
                        mark: None,
                    }),
                    1 => a.unreachable.push(RobotId(r)),
                    2 => a.unplaced.push(RobotId(r)),
                    // A goal mark: distinct per robot (ids of any size), no gain, not shared.
                    _ => a.goals.push(AssignedGoal {
                        robot: RobotId(r),
                        x_m,
                        y_m,
                        path_cost_m,
                        gain_m2: 0.0,
                        cost: path_cost_m,
                        shared: false,
                        mark: Some(u32::from(r).wrapping_mul(0x0001_0003) ^ (round as u32)),
                    }),
                }
            }
            a.frontiers =
                u32::try_from(a.goals.iter().filter(|g| g.is_frontier()).count()).unwrap();
            a
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn frontier_assignment_round_trips(
        s in node_id(), q in any::<u64>(), t in any::<u64>(), p in frontier_assignment()
    ) {
        for g in &p.goals {
            prop_assert_eq!(p.goal_of(g.robot), Some(g));
            if let Some(mark) = g.mark {
                prop_assert_eq!(p.taker_of(mark), Some(g.robot));
            }
        }
        round_trip(s, q, t, p)?;
    }
}

#[test]
fn frontier_assignment_rejects_bad_fields() {
    let s = NodeId::Robot(RobotId(1));
    let enc = |a: FrontierAssignment| encode(&Envelope::new(s, 0, 0, a));
    assert!(enc(samples::frontier_assignment()).is_ok());
    let a = samples::frontier_assignment();
    assert_eq!(a.goal_of(RobotId(3)).map(|g| g.x_m), Some(-7.0));
    assert!(a.goal_of(RobotId(2)).is_none());
    // Robot 4 took the operator's goal mark for any robot; nobody took mark 8.
    assert_eq!(a.taker_of(0x0010_0007), Some(RobotId(4)));
    assert!(a.goal_of(RobotId(4)).is_some_and(|g| !g.is_frontier()));
    assert_eq!(a.taker_of(8), None);
    // Goal marks alone need no frontier.
    let mut marks_only = a.clone();
    marks_only.goals.retain(|g| g.mark.is_some());
    marks_only.frontiers = 0;
    assert!(enc(marks_only).is_ok());
    type Mutation = Box<dyn Fn(&mut FrontierAssignment)>;
    let bad: Vec<(&str, Mutation)> = vec![
        ("no validity", Box::new(|a| a.valid_for_ms = 0)),
        (
            "validity over a minute",
            Box::new(|a| a.valid_for_ms = msg::assignment::MAX_ASSIGNMENT_VALID_MS + 1),
        ),
        ("NaN goal", Box::new(|a| a.goals[0].x_m = f32::NAN)),
        (
            "infinite goal",
            Box::new(|a| a.goals[1].y_m = f32::INFINITY),
        ),
        ("negative path", Box::new(|a| a.goals[0].path_cost_m = -1.0)),
        ("negative gain", Box::new(|a| a.goals[0].gain_m2 = -0.5)),
        ("NaN cost", Box::new(|a| a.goals[0].cost = f32::NAN)),
        ("unsorted goals", Box::new(|a| a.goals.swap(0, 1))),
        (
            "duplicate goal",
            Box::new(|a| a.goals[1].robot = a.goals[0].robot),
        ),
        (
            "goal and unplaced",
            Box::new(|a| a.unplaced = vec![RobotId(3)]),
        ),
        (
            "goal and unreachable",
            Box::new(|a| a.unreachable = vec![RobotId(1), RobotId(2)]),
        ),
        (
            "unsorted unplaced",
            Box::new(|a| a.unplaced = vec![RobotId(9), RobotId(5)]),
        ),
        ("goals without frontiers", Box::new(|a| a.frontiers = 0)),
        ("shared goal mark", Box::new(|a| a.goals[2].shared = true)),
        (
            "goal mark with a gain",
            Box::new(|a| a.goals[2].gain_m2 = 1.0),
        ),
        (
            "goal mark given twice",
            Box::new(|a| {
                a.goals[0].mark = a.goals[2].mark;
                a.goals[0].gain_m2 = 0.0;
            }),
        ),
        (
            "too many unplaced",
            Box::new(|a| {
                a.unplaced = (100..100 + 1 + msg::map::MAX_PLACED_ROBOTS as u16)
                    .map(RobotId)
                    .collect();
            }),
        ),
    ];
    for (what, edit) in bad {
        let mut a = samples::frontier_assignment();
        edit(&mut a);
        assert!(
            matches!(enc(a.clone()), Err(WireError::InvalidField { .. })),
            "{what}: encoded"
        );
        // A peer that skips the check is still refused on decode: encode the payload by
        // hand behind a valid header.
        let mut bytes = encode(&Envelope::new(s, 0, 0, samples::frontier_assignment())).unwrap();
        let good_payload = postcard::to_stdvec(&samples::frontier_assignment()).unwrap();
        bytes.truncate(bytes.len() - good_payload.len());
        bytes.extend(postcard::to_stdvec(&a).unwrap());
        assert!(
            matches!(
                decode::<FrontierAssignment>(&bytes),
                Err(WireError::InvalidField { .. })
            ),
            "{what}: decoded"
        );
    }
    // Strict decoding of the goal mark: an option tag other than 0 (none) or 1 (some) is
    // malformed. The sample's last goal ends with `mark: Some(id)` and then the two
    // one-robot lists: the tag sits before the id's varint.
    let a = samples::frontier_assignment();
    let payload = postcard::to_stdvec(&a).unwrap();
    let id_varint = postcard::to_stdvec(&0x0010_0007u32).unwrap();
    let tail = 1 + id_varint.len() + 2 + 2;
    let tag_at = payload.len() - tail;
    assert_eq!(payload[tag_at], 1, "the mark's option tag");
    let header = {
        let mut b = encode(&Envelope::new(s, 0, 0, a)).unwrap();
        b.truncate(b.len() - payload.len());
        b
    };
    let mut bad = payload.clone();
    bad[tag_at] = 2;
    let bytes = [header.clone(), bad].concat();
    assert!(matches!(
        decode::<FrontierAssignment>(&bytes),
        Err(WireError::Malformed(_))
    ));
    // Cut inside the mark's id: malformed, never a guess.
    let cut = [header, payload[..tag_at + 2].to_vec()].concat();
    assert!(decode::<FrontierAssignment>(&cut).is_err());
}
