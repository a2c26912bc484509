//! The Foxglove bridge: a WebSocket client speaking the Foxglove WebSocket protocol (the
//! SDK's `foxglove.sdk.v1` subprotocol, formerly `foxglove.websocket.v1`) connects to the
//! console's Foxglove server, subscribes to a robot's scan channel and receives scans
//! published on the mesh, decoded from the `foxglove.LaserScan` protobuf.

use std::time::Duration;

use foxglove::Decode;
use foxglove::schemas::LaserScan as FoxgloveScan;
use futures_util::{SinkExt, StreamExt};
use meshslam_wire::keys::{self, Topic};
use meshslam_wire::{Envelope, NodeId, RobotId, encode};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

use crate::{Rig, half_circle_scan, publish_robot, within};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foxglove_client_subscribes_to_a_scan_channel_and_receives_scans() {
    let rig = Rig::with("console-fox", |c| {
        c.foxglove_listen = "127.0.0.1:0".to_owned();
    })
    .await;
    let addr = rig
        .console()
        .foxglove_addr
        .expect("the foxglove server is on");
    let robot = rig.robot_session(4).await;
    let ranges: Vec<f32> = (0..181).map(|i| 1.0 + i as f32 * 0.01).collect();
    let scan = half_circle_scan(&ranges);
    // The robot keeps publishing scans and poses, as a real one does.
    let publisher = {
        let mission = rig.mission.clone();
        let robot = robot.clone();
        let scan = scan.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            for seq in 1u64.. {
                tick.tick().await;
                publish_robot(&robot, &mission, 4, seq).await;
                let env =
                    Envelope::new(NodeId::Robot(RobotId(4)), seq, 1_500_000_000, scan.clone());
                robot
                    .put(
                        keys::robot(&mission, RobotId(4), Topic::Scan),
                        encode(&env).unwrap(),
                    )
                    .await
                    .unwrap();
            }
        })
    };

    let mut request = format!("ws://{addr}").into_client_request().unwrap();
    request.headers_mut().insert(
        "sec-websocket-protocol",
        HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let (mut ws, response) = within(
        "websocket connect",
        tokio_tungstenite::connect_async(request),
    )
    .await
    .unwrap();
    assert_eq!(
        response.headers()["sec-websocket-protocol"],
        "foxglove.sdk.v1"
    );
    let mut server_info = false;
    let mut subscribed = false;
    let (received, topics) = within("a scan over the Foxglove WebSocket", async {
        let mut topics: Vec<String> = Vec::new();
        let mut scan = None;
        loop {
            if let Some(scan) = &scan
                && ["/tf", "/robot4/pose"]
                    .iter()
                    .all(|w| topics.iter().any(|t| t == w))
            {
                return (Clone::clone(scan), topics);
            }
            let msg = ws.next().await.expect("the server closed").unwrap();
            match msg {
                Message::Text(text) => {
                    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
                    match v["op"].as_str() {
                        Some("serverInfo") => server_info = true,
                        Some("advertise") => {
                            for ch in v["channels"].as_array().unwrap() {
                                let topic = ch["topic"].as_str().unwrap().to_owned();
                                if topic == "/robot4/scan" && !subscribed {
                                    assert_eq!(ch["schemaName"], "foxglove.LaserScan");
                                    assert_eq!(ch["encoding"], "protobuf");
                                    let sub = serde_json::json!({
                                        "op": "subscribe",
                                        "subscriptions": [{"id": 1, "channelId": ch["id"]}],
                                    });
                                    ws.send(Message::Text(sub.to_string().into()))
                                        .await
                                        .unwrap();
                                    subscribed = true;
                                }
                                topics.push(topic);
                            }
                        }
                        _ => {}
                    }
                }
                Message::Binary(data) if subscribed && scan.is_none() => {
                    // Message data: opcode 1, subscription id (u32 LE), log time (u64 LE),
                    // then the protobuf payload.
                    assert_eq!(data[0], 0x01, "message data opcode");
                    let sub = u32::from_le_bytes(data[1..5].try_into().unwrap());
                    assert_eq!(sub, 1);
                    scan = Some(FoxgloveScan::decode(&data[13..]).unwrap());
                }
                _ => {}
            }
        }
    })
    .await;
    assert!(server_info, "serverInfo comes first");
    assert_eq!(received.frame_id, "robot4/base_link");
    assert_eq!(received.ranges.len(), 181);
    for (got, want) in received.ranges.iter().zip(&ranges) {
        // Quantised on the wire in range_step_m steps.
        assert!((got - f64::from(*want)).abs() < 0.01, "{got} vs {want}");
    }
    assert!((received.start_angle + std::f64::consts::FRAC_PI_2).abs() < 1e-6);
    assert!((received.end_angle - std::f64::consts::FRAC_PI_2).abs() < 1e-4);
    let stamp = received.timestamp.unwrap();
    assert_eq!((stamp.sec(), stamp.nsec()), (1, 500_000_000));
    for want in ["/tf", "/robot4/pose"] {
        assert!(
            topics.iter().any(|t| t == want),
            "{want} advertised: {topics:?}"
        );
    }
    ws.close(None).await.unwrap();
    publisher.abort();
    robot.close().await.unwrap();
    rig.stop().await;
}
