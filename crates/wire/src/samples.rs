//! Typical messages, deterministic, for sizing the protocol (docs/wire.md), the codec
//! benchmark and tests. Not used on the mesh.

use std::f32::consts::PI;

use crate::chunking::{Submap, quantise_log_odds};
use crate::ids::{NodeId, RobotId};
use crate::msg::assignment::{AssignedGoal, FrontierAssignment};
use crate::msg::bus::{CameraBlob, MotionRequest, SensorFrame};
use crate::msg::command::{Command, MissionCommand};
use crate::msg::link::LinkQuality;
use crate::msg::map::{
    GlobalMapSummary, GlobalMapTile, RobotPlacement, TILE_CELLS, TileRef, UNKNOWN_CELL,
};
use crate::msg::mark::{MapMark, MarkKind};
use crate::msg::ooi::{ObjectOfInterest, OoiKind, OoiStatus};
use crate::msg::pose::{Frame, PoseEstimate};
use crate::msg::relay::{Neighbour, RelayTelemetry, WhatAmI};
use crate::msg::replication::{
    ConstraintDecision, HeldRanges, SeqRange, SubmapIndex, SubmapRequest, SubmapWant,
};
use crate::msg::sensor::{Gyro, LaserScan, Odometry, Sonar, SonarLayout};
use crate::msg::status::{LinkSummary, MapVersion, Mode, RobotRole, Status};
use crate::msg::submap::{SubmapGeometry, SubmapId};

/// Distance from `(x, y)` along `angle` to the walls of the axis-aligned room
/// `[0, w] x [0, h]` (the point is inside).
fn ray_to_room(x: f32, y: f32, angle: f32, w: f32, h: f32) -> f32 {
    let (dx, dy) = (angle.cos(), angle.sin());
    let tx = if dx > 1e-6 {
        (w - x) / dx
    } else if dx < -1e-6 {
        -x / dx
    } else {
        f32::INFINITY
    };
    let ty = if dy > 1e-6 {
        (h - y) / dy
    } else if dy < -1e-6 {
        -y / dy
    } else {
        f32::INFINITY
    };
    tx.min(ty)
}

/// A 181-beam, 1° scan (SICK LMS-style, 80 m max) from inside a 12 m x 8 m room with a
/// 1.2 m open doorway in the far wall through which the beams see nothing.
pub fn laser_scan_181() -> LaserScan {
    let (x, y, heading) = (3.7_f32, 2.9_f32, 0.35_f32);
    let ranges: Vec<f32> = (0..181)
        .map(|i| {
            let a = heading - PI / 2.0 + (i as f32).to_radians();
            let r = ray_to_room(x, y, a, 12.0, 8.0);
            let hit_x = x + r * a.cos();
            let hit_y = y + r * a.sin();
            // Doorway in the wall x = 12 between y = 4.0 and 5.2: no return.
            if (hit_x - 12.0).abs() < 1e-3 && (4.0..5.2).contains(&hit_y) {
                f32::INFINITY
            } else {
                r
            }
        })
        .collect();
    LaserScan::from_ranges_m(-PI / 2.0, 1f32.to_radians(), 81.0, &ranges)
        .unwrap_or_else(|e| sample_bug(&e))
}

pub fn odometry() -> Odometry {
    Odometry {
        x_m: 12.345,
        y_m: -3.21,
        theta_rad: 1.234,
        v_mps: 0.45,
        omega_radps: -0.12,
    }
}

pub fn gyro() -> Gyro {
    Gyro {
        yaw_rate_radps: -0.118,
    }
}

/// A Pioneer-style 16-sonar ring, 5 m range, a few without echo.
pub fn sonar_ring_16() -> Sonar {
    let ranges_mm = (0..16u16)
        .map(|i| {
            if i % 5 == 4 {
                0
            } else {
                Sonar::mm_from_m(0.8 + 0.27 * f32::from(i), 5.0)
            }
        })
        .collect();
    Sonar {
        range_max_m: 5.0,
        beam_width_rad: 0.26,
        layout: SonarLayout::Ring {
            count: 16,
            radius_m: 0.22,
            first_rad: 0.0,
            spacing_rad: 2.0 * PI / 16.0,
        },
        ranges_mm,
    }
}

pub fn pose_estimate() -> PoseEstimate {
    PoseEstimate {
        x_m: 12.31,
        y_m: -3.18,
        theta_rad: 1.229,
        covariance: [0.0025, 0.0003, 0.0001, 0.0031, -0.0002, 0.0009],
        frame: Frame::Global,
    }
}

/// A 100 x 100-cell (10 000) sub-map at 5 cm: a room corner seen by a few scans — mostly
/// unknown, a fan of free space with log-odds that vary with how often each cell was
/// seen, and two walls of occupied cells.
pub fn submap_10k() -> Submap {
    let (w, h) = (100u32, 100u32);
    let mut cells = vec![0i8; (w * h) as usize];
    let (cx, cy) = (20.0_f32, 50.0_f32);
    for row in 0..h {
        for col in 0..w {
            let (fx, fy) = (col as f32 + 0.5, row as f32 + 0.5);
            let (dx, dy) = (fx - cx, fy - cy);
            let dist = (dx * dx + dy * dy).sqrt();
            let bearing = dy.atan2(dx);
            let idx = (row * w + col) as usize;
            // How many scans saw this cell: 1..=6, from a well-mixed hash of the index
            // (no artificial regularity for the compressor to exploit).
            let seen = 1 + (splitmix64(idx as u64) % 6) as i32;
            let wall_x = col == 85 && (10..95).contains(&row);
            let wall_y = row == 10 && (20..=85).contains(&col);
            if bearing.abs() < 1.1 && (wall_x || wall_y) {
                cells[idx] = quantise_log_odds(0.85 * seen as f32);
            } else if bearing.abs() < 1.1 && dist < 75.0 && col < 85 && row > 10 {
                cells[idx] = quantise_log_odds(-0.4 * seen as f32);
            }
        }
    }
    let geometry = SubmapGeometry {
        anchor_x_m: 4.2,
        anchor_y_m: -1.3,
        anchor_theta_rad: 0.31,
        origin_x_m: -2.5,
        origin_y_m: -2.5,
        resolution_m: 0.05,
        width: w,
        height: h,
    };
    let id = SubmapId {
        robot: RobotId(3),
        seq: 17,
    };
    Submap::new(id, geometry, cells).unwrap_or_else(|e| sample_bug(&e))
}

/// SplitMix64's finaliser: a fixed, well-mixed hash.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The samples are fixed data; one that fails its own validation is a bug in this file.
#[allow(clippy::panic)]
fn sample_bug(e: &dyn std::error::Error) -> ! {
    panic!("meshslam-wire sample is invalid: {e}")
}

pub fn status() -> Status {
    Status {
        battery_pct: 76.5,
        mode: Mode::Exploring,
        goal_mark: None,
        role: RobotRole::Follower,
        carries_relay: true,
        map: Some(MapVersion {
            version: 42,
            digest: [0xab; 32],
        }),
        link_summary: vec![
            LinkSummary {
                peer: NodeId::Relay(1),
                rssi_dbm: -61.0,
                loss: 0.02,
                up: true,
            },
            LinkSummary {
                peer: NodeId::Robot(RobotId(2)),
                rssi_dbm: -78.5,
                loss: 0.21,
                up: true,
            },
            LinkSummary {
                peer: NodeId::Robot(RobotId(4)),
                rssi_dbm: -93.0,
                loss: 1.0,
                up: false,
            },
        ],
    }
}

pub fn teleop() -> Command {
    Command::Teleop {
        v_mps: 0.4,
        omega_radps: 0.3,
        expires_at_ns: 1_765_650_000_500_000_000,
    }
}

pub fn go_to() -> Command {
    Command::Mission(MissionCommand::GoTo {
        x_m: 18.5,
        y_m: 6.25,
    })
}

pub fn link_quality() -> LinkQuality {
    LinkQuality {
        a: NodeId::Robot(RobotId(1)),
        b: NodeId::Relay(2),
        rssi_dbm: -71.5,
        loss: 0.04,
        latency_ms: 3.2,
        rate_kbps: 11_000.0,
        up: true,
    }
}

pub fn object_of_interest() -> ObjectOfInterest {
    ObjectOfInterest {
        id: 7,
        robot: RobotId(3),
        x_m: 15.2,
        y_m: 4.8,
        covariance: [0.04, 0.005, 0.03],
        frame: Frame::Global,
        kind: OoiKind::Victim,
        status: OoiStatus::Unconfirmed,
        confidence: 0.82,
        first_seen_ns: 1_765_650_000_000_000_000,
        note: String::new(),
    }
}

pub fn relay_telemetry() -> RelayTelemetry {
    let zid = |n: u8| format!("{n:02x}5e3a91c07d2b44f8a1e06c9d3b7f12");
    RelayTelemetry {
        zid: zid(1),
        uptime_ns: 3_600_000_000_000,
        neighbours: (2..6)
            .map(|n| Neighbour {
                zid: zid(n),
                whatami: if n == 2 {
                    WhatAmI::Router
                } else {
                    WhatAmI::Peer
                },
                bytes_in: 48_000_000 + u64::from(n) * 1_234_567,
                bytes_out: 51_000_000 + u64::from(n) * 7_654_321,
                last_seen_ns: 1_765_650_000_000_000_000 + u64::from(n) * 1_000_000,
            })
            .collect(),
    }
}

/// A tile with a wall along one edge and free space beside it, the rest unknown.
#[allow(clippy::expect_used)] // the cell count is right by construction
pub fn global_map_tile() -> GlobalMapTile {
    let n = usize::from(TILE_CELLS);
    let cells: Vec<u8> = (0..n * n)
        .map(|i| match i % n {
            0 => 100,
            1..=20 => 0,
            _ => UNKNOWN_CELL,
        })
        .collect();
    GlobalMapTile::new(7, -2, 3, 0.05, &cells).expect("a full tile")
}

/// A 3-robot map of 120 tiles.
pub fn global_map_summary() -> GlobalMapSummary {
    GlobalMapSummary {
        version: MapVersion {
            version: 7,
            digest: [0x5a; 32],
        },
        master: RobotId(1),
        resolution_m: 0.05,
        submap_count: 42,
        constraint_count: 9,
        tiles: (0..120)
            .map(|i| TileRef {
                tx: i % 12 - 6,
                ty: i / 12 - 5,
                hash: [i as u8; 8],
            })
            .collect(),
        robots: (1..=3)
            .map(|r| RobotPlacement {
                robot: RobotId(r),
                x_m: f32::from(r) * 3.0,
                y_m: -1.5,
                theta_rad: 0.2 * f32::from(r),
            })
            .collect(),
    }
}

pub fn map_mark() -> MapMark {
    MapMark {
        id: 3,
        kind: MarkKind::DangerZone,
        x_m: 12.5,
        y_m: -4.0,
        radius_m: 2.0,
        frame: Frame::Global,
        for_robot: None,
        label: "unstable ceiling".to_owned(),
        removed: false,
    }
}

/// One simulator tick for one robot: odometry, gyro, the 181-beam scan, one blob.
pub fn sensor_frame() -> SensorFrame {
    SensorFrame {
        tick: 1234,
        odometry: Some(odometry()),
        gyro: Some(gyro()),
        scan: Some(laser_scan_181()),
        sonar: None,
        blobs: vec![CameraBlob {
            kind: OoiKind::Victim,
            edge_points_px: (0..24)
                .map(|i| {
                    let a = i as f32 * PI / 12.0;
                    [320.0 + 40.0 * a.cos(), 240.0 + 25.0 * a.sin()]
                })
                .collect(),
            object_width_m: 0.5,
        }],
        battery_pct: 87.5,
        radio_links: Some(status().link_summary),
    }
}

pub fn motion_request() -> MotionRequest {
    MotionRequest {
        tick: 1234,
        v_mps: 0.4,
        omega_radps: -0.3,
    }
}

/// What robot 2 of three holds after a partition: its own 40 sub-maps, most of robot 1's
/// and a gap in robot 3's.
pub fn submap_index() -> SubmapIndex {
    SubmapIndex {
        held: vec![
            HeldRanges {
                robot: RobotId(1),
                ranges: vec![SeqRange { first: 0, last: 35 }],
            },
            HeldRanges {
                robot: RobotId(2),
                ranges: vec![SeqRange { first: 0, last: 39 }],
            },
            HeldRanges {
                robot: RobotId(3),
                ranges: vec![
                    SeqRange { first: 0, last: 11 },
                    SeqRange {
                        first: 14,
                        last: 20,
                    },
                ],
            },
        ],
        count: 36 + 40 + 12 + 7,
        set_digest: [0xa7, 0x11, 0x02, 0x9c, 0x5e, 0x00, 0xff, 0x31],
        may_be_master: true,
        master: Some(RobotId(1)),
        candidates: vec![RobotId(1), RobotId(2), RobotId(3)],
    }
}

/// Two whole sub-maps and two chunks of a third.
pub fn submap_request() -> SubmapRequest {
    SubmapRequest {
        wants: vec![
            SubmapWant {
                submap: SubmapId {
                    robot: RobotId(3),
                    seq: 12,
                },
                chunks: vec![],
            },
            SubmapWant {
                submap: SubmapId {
                    robot: RobotId(3),
                    seq: 13,
                },
                chunks: vec![],
            },
            SubmapWant {
                submap: SubmapId {
                    robot: RobotId(3),
                    seq: 21,
                },
                chunks: vec![1, 3],
            },
        ],
    }
}

pub fn constraint_decision() -> ConstraintDecision {
    ConstraintDecision {
        a: SubmapId {
            robot: RobotId(1),
            seq: 4,
        },
        b: SubmapId {
            robot: RobotId(3),
            seq: 17,
        },
        reject: true,
    }
}

pub fn constraint_list() -> crate::ConstraintList {
    use crate::{ConstraintStatus, ListedConstraint};
    let id = |robot, seq| SubmapId {
        robot: RobotId(robot),
        seq,
    };
    crate::ConstraintList {
        version: crate::MapVersion {
            version: 12,
            digest: [0x5a; 32],
        },
        master: RobotId(1),
        total: 2,
        constraints: vec![
            ListedConstraint {
                a: id(1, 4),
                b: id(3, 17),
                x_m: 1.25,
                y_m: -0.5,
                theta_rad: 0.3,
                score: 0.82,
                status: ConstraintStatus::Accepted,
            },
            ListedConstraint {
                a: id(2, 0),
                b: id(3, 2),
                x_m: 0.0,
                y_m: 4.0,
                theta_rad: -1.5,
                score: 0.41,
                status: ConstraintStatus::RejectedByConsistency,
            },
        ],
    }
}

/// Four placed robots: two got a frontier, one the operator's goal mark 0x0010_0007 (a
/// goal for any robot), one found no frontier reachable; a fifth is not placed yet.
pub fn frontier_assignment() -> FrontierAssignment {
    FrontierAssignment {
        version: MapVersion {
            version: 12,
            digest: [0x3c; 32],
        },
        master: RobotId(1),
        round: 41,
        valid_for_ms: 7_500,
        frontiers: 5,
        goals: vec![
            AssignedGoal {
                robot: RobotId(1),
                x_m: 4.25,
                y_m: -1.5,
                path_cost_m: 6.1,
                gain_m2: 11.0,
                cost: 2.8,
                shared: false,
                mark: None,
            },
            AssignedGoal {
                robot: RobotId(3),
                x_m: -7.0,
                y_m: 2.75,
                path_cost_m: 9.4,
                gain_m2: 20.5,
                cost: 3.25,
                shared: false,
                mark: None,
            },
            AssignedGoal {
                robot: RobotId(4),
                x_m: 1.5,
                y_m: 8.0,
                path_cost_m: 12.5,
                gain_m2: 0.0,
                cost: 12.5,
                shared: false,
                mark: Some(0x0010_0007),
            },
        ],
        unreachable: vec![RobotId(2)],
        unplaced: vec![RobotId(5)],
    }
}

/// Three landmarks of an MR.CLAM-like map, in the sender's local frame.
pub fn landmark_map() -> crate::LandmarkMap {
    use crate::msg::landmark::SharedLandmark;
    crate::LandmarkMap {
        frame: crate::Frame::Local,
        landmarks: vec![
            SharedLandmark {
                id: 6,
                x_m: 0.93,
                y_m: -3.45,
                covariance_m2: [0.0021, 0.0004, 0.0017],
                observations: 412,
            },
            SharedLandmark {
                id: 11,
                x_m: 4.01,
                y_m: 1.25,
                covariance_m2: [0.04, -0.01, 0.09],
                observations: 3,
            },
            SharedLandmark {
                id: 20,
                x_m: -1.5,
                y_m: 2.75,
                covariance_m2: [0.25, 0.0, 0.25],
                observations: 1,
            },
        ],
    }
}
