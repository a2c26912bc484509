//! Exports of the mission picture: objects of interest as CSV and GeoJSON, and the
//! mission report (JSON).
//!
//! Coordinates are map-frame metres, not WGS 84: a collapsed building has no GPS. Every
//! object carries its `frame`: `map` (the merged global map) or `robotN/local` (the
//! finder's own local SLAM frame, before a global map existed). The GeoJSON says so in a
//! top-level `meshslam_crs` member; GIS tools that assume longitude/latitude will place the
//! points near (0°, 0°) at metre-sized offsets, which is why the frame is spelled out.

use serde::Serialize;
use serde_json::{Value, json};

use crate::state::{Alert, LinkView, MapView, MissionState, OoiView};

/// The CSV header of [`oois_csv`].
pub const OOI_CSV_HEADER: &str = "robot,id,kind,status,x_m,y_m,cov_xx_m2,cov_xy_m2,cov_yy_m2,confidence,frame,first_seen_ns,note";

/// One CSV field, quoted when it holds a comma, quote, or line break (RFC 4180).
fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

/// Objects of interest as CSV (RFC 4180, header line first, CRLF line ends).
pub fn oois_csv(state: &MissionState) -> String {
    let mut out = String::from(OOI_CSV_HEADER);
    out.push_str("\r\n");
    for o in state.oois() {
        let [xx, xy, yy] = o.covariance;
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}\r\n",
            o.robot,
            o.id,
            csv_field(&o.kind),
            o.status,
            o.x_m,
            o.y_m,
            xx,
            xy,
            yy,
            o.confidence,
            csv_field(&o.frame),
            o.first_seen_ns,
            csv_field(&o.note)
        ));
    }
    out
}

fn feature(o: &OoiView) -> Value {
    json!({
        "type": "Feature",
        "id": format!("{}-{}", o.robot, o.id),
        "geometry": {"type": "Point", "coordinates": [o.x_m, o.y_m]},
        "properties": {
            "robot": o.robot,
            "id": o.id,
            "kind": o.kind,
            "status": o.status,
            "covariance_m2": o.covariance,
            "confidence": o.confidence,
            "frame": o.frame,
            "first_seen_ns": o.first_seen_ns,
            "note": o.note,
        },
    })
}

/// Objects of interest as a GeoJSON FeatureCollection of Points (map-frame metres).
pub fn oois_geojson(state: &MissionState) -> Value {
    json!({
        "type": "FeatureCollection",
        "meshslam_crs": "map-frame metres (x, y of the frame named in each feature's frame property), not WGS 84",
        "features": state.oois().map(feature).collect::<Vec<_>>(),
    })
}

#[derive(Debug, Serialize)]
struct RobotReport {
    id: u16,
    role: Option<&'static str>,
    mode: Option<&'static str>,
    battery_pct: Option<f32>,
    carries_relay: bool,
    lost: bool,
    last_seen_ns: u64,
    /// Last pose `[x_m, y_m, theta_rad]` and its frame.
    pose: Option<[f32; 3]>,
    frame: Option<&'static str>,
    /// Length of the kept trajectory (m).
    distance_m: f64,
    trajectory_points: usize,
}

#[derive(Debug, Serialize)]
struct OoiCounts {
    total: usize,
    unconfirmed: usize,
    confirmed: usize,
    resolved: usize,
}

/// The mission report: what a debrief needs, as JSON.
#[derive(Debug, Serialize)]
pub struct MissionReport {
    mission: String,
    generated_at_ns: u64,
    /// The recording this console is replaying, if it is.
    replay_of: Option<String>,
    master: Option<u16>,
    map: Option<MapView>,
    robots: Vec<RobotReport>,
    objects: OoiCounts,
    objects_of_interest: Vec<OoiView>,
    links: Vec<LinkView>,
    alerts: Vec<Alert>,
    malformed_messages: u64,
}

/// Builds the mission report at `now_ns`.
pub fn mission_report(
    state: &MissionState,
    mission: &str,
    now_ns: u64,
    replay_of: Option<String>,
) -> MissionReport {
    let robots = state
        .robots()
        .map(|r| {
            let distance_m = r
                .trajectory_map_m
                .windows(2)
                .map(|w| f64::from((w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])))
                .sum();
            RobotReport {
                id: r.id,
                role: r.role,
                mode: r.mode,
                battery_pct: r.battery_pct,
                carries_relay: r.carries_relay,
                lost: r.lost,
                last_seen_ns: r.last_seen_ns,
                pose: r.pose,
                frame: r.frame,
                distance_m,
                trajectory_points: r.trajectory_map_m.len(),
            }
        })
        .collect();
    let oois: Vec<OoiView> = state.oois().cloned().collect();
    let count = |status: &str| oois.iter().filter(|o| o.status == status).count();
    MissionReport {
        mission: mission.to_owned(),
        generated_at_ns: now_ns,
        replay_of,
        master: state.master(),
        map: state.map_version(),
        robots,
        objects: OoiCounts {
            total: oois.len(),
            unconfirmed: count("unconfirmed"),
            confirmed: count("confirmed"),
            resolved: count("resolved"),
        },
        objects_of_interest: oois,
        links: state.links().cloned().collect(),
        alerts: state.alerts().cloned().collect(),
        malformed_messages: state.malformed,
    }
}
