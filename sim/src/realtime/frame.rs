//! One robot's tick of sensor readings as the sensor bus carries it ([`SensorFrame`]), and
//! the simulated battery.

use meshslam_agent::node::SensorInput;
use meshslam_wire::WireError;
use meshslam_wire::msg::bus::{MAX_BLOB_POINTS, MAX_BLOBS};
use meshslam_wire::{Gyro, LaserScan, Odometry, SensorFrame, Sonar, SonarLayout, SonarMount};

/// The simulated battery: 0.5 %/min standing plus 2 % per 100 m driven.
#[allow(clippy::cast_possible_truncation, clippy::cast_precision_loss)]
pub fn battery_pct(now_ns: u64, driven_m: f64) -> f32 {
    let minutes = now_ns as f64 / 60e9;
    (100.0 - 0.5 * minutes - 0.02 * driven_m).clamp(0.0, 100.0) as f32
}

/// The frame of tick `tick` (quantised as the wire wants: ranges to the scan's step,
/// sonar to millimetres; at most [`MAX_BLOBS`] blobs of [`MAX_BLOB_POINTS`] points).
#[allow(clippy::cast_possible_truncation)]
pub fn frame_of(
    tick: u64,
    input: &SensorInput,
    battery_pct: f32,
) -> Result<SensorFrame, WireError> {
    let odometry = input.odometry.map(|o| {
        let p = o.odometry.odom_from_robot;
        Odometry {
            x_m: p.x_m as f32,
            y_m: p.y_m as f32,
            theta_rad: p.theta_rad as f32,
            v_mps: o.v_mps as f32,
            omega_radps: o.omega_radps as f32,
        }
    });
    let gyro = input.gyro.map(|g| Gyro {
        yaw_rate_radps: g.yaw_rate_radps as f32,
    });
    let scan = input
        .scan
        .as_ref()
        .map(|s| {
            LaserScan::from_ranges_m(
                s.angle_min_rad as f32,
                s.angle_increment_rad as f32,
                s.range_max_m as f32,
                &s.ranges_m,
            )
        })
        .transpose()?;
    let sonar = input.sonar.as_ref().map(|s| {
        let range_max_m = s.range_max_m as f32;
        Sonar {
            range_max_m,
            beam_width_rad: s.beam_width_rad as f32,
            layout: SonarLayout::Explicit(
                s.readings
                    .iter()
                    .map(|(p, _)| SonarMount {
                        x_m: p.x_m as f32,
                        y_m: p.y_m as f32,
                        theta_rad: p.theta_rad as f32,
                    })
                    .collect(),
            ),
            ranges_mm: s
                .readings
                .iter()
                .map(|(_, r)| Sonar::mm_from_m(*r, range_max_m))
                .collect(),
        }
    });
    let blobs = input
        .blobs
        .iter()
        .take(MAX_BLOBS)
        .map(|b| {
            let mut b = b.clone();
            b.edge_points_px.truncate(MAX_BLOB_POINTS);
            b
        })
        .collect();
    Ok(SensorFrame {
        tick,
        odometry,
        gyro,
        scan,
        sonar,
        blobs,
        battery_pct,
        radio_links: input.radio_links.clone(),
    })
}
