//! Raw sensor messages: laser scan, odometry, gyro, sonar ring.

use std::f32::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};
use crate::error::WireError;
use crate::validate::{finite, in_range, max_len, non_negative, positive};

/// Most beams a scan may carry (a 0.044° scanner over 360°).
pub const MAX_SCAN_BEAMS: usize = 8192;
/// Largest quantised range [`LaserScan::from_ranges_m`] produces (14 bits: the range
/// quantum is at most `range_max_m / 16383`).
pub const MAX_RANGE_STEPS: u16 = 16_383;
/// Finest range quantum used by [`LaserScan::from_ranges_m`].
pub const MIN_RANGE_STEP_M: f32 = 0.001;

/// One planar laser scan in the laser frame.
///
/// Ranges are quantised: `ranges[i] * range_step_m` metres, `0` meaning "no return" (the
/// beam saw nothing up to `range_max_m`: free space, never an obstacle).
/// [`LaserScan::from_ranges_m`] picks `range_step_m = max(1 mm, range_max_m / 16383)`:
/// 1 mm up to a 16 m scanner, 1.8 mm for a 30 m one, 5 mm for an 81 m SICK, far below
/// those sensors' noise. On the wire each range is the difference from the previous
/// beam's as a zigzag varint: one byte while neighbouring beams differ by under 64 steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    pub angle_min_rad: f32,
    /// Signed angle between consecutive beams (negative for a clockwise scanner).
    pub angle_increment_rad: f32,
    pub range_max_m: f32,
    pub range_step_m: f32,
    /// Quantised ranges; 0 = no return. On the wire each is sent as the zigzag-varint
    /// difference from the previous beam's (one byte for most beams).
    #[serde(with = "crate::delta_serde")]
    pub ranges: Vec<u16>,
}

impl LaserScan {
    /// Quantises ranges in metres. Readings that are non-finite, `<= 0` or `>= range_max_m`
    /// become "no return".
    pub fn from_ranges_m(
        angle_min_rad: f32,
        angle_increment_rad: f32,
        range_max_m: f32,
        ranges_m: &[f32],
    ) -> Result<Self, WireError> {
        positive("range_max_m", range_max_m)?;
        let range_step_m = (range_max_m / f32::from(MAX_RANGE_STEPS)).max(MIN_RANGE_STEP_M);
        let ranges = ranges_m
            .iter()
            .map(|&r| {
                if r.is_finite() && r > 0.0 && r < range_max_m {
                    // In 1..=MAX_RANGE_STEPS by construction of the step; the float-to-int
                    // cast saturates, the clamp keeps 0 reserved for "no return".
                    ((r / range_step_m).round() as u16).clamp(1, MAX_RANGE_STEPS)
                } else {
                    0
                }
            })
            .collect();
        let scan = Self {
            angle_min_rad,
            angle_increment_rad,
            range_max_m,
            range_step_m,
            ranges,
        };
        scan.validate()?;
        Ok(scan)
    }

    pub fn len(&self) -> usize {
        self.ranges.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// Range of beam `i` in metres; `None` for "no return" or an index past the end.
    pub fn range_m(&self, i: usize) -> Option<f32> {
        match self.ranges.get(i) {
            Some(&q) if q > 0 => Some(f32::from(q) * self.range_step_m),
            _ => None,
        }
    }

    /// Bearing of beam `i` in the laser frame.
    pub fn angle_rad(&self, i: usize) -> f32 {
        self.angle_min_rad + self.angle_increment_rad * i as f32
    }

    /// Every beam as `(angle_rad, range_m)`, `None` for no return.
    pub fn beams(&self) -> impl Iterator<Item = (f32, Option<f32>)> + '_ {
        (0..self.ranges.len()).map(|i| (self.angle_rad(i), self.range_m(i)))
    }

    /// Ranges in metres with `f32::INFINITY` for no return (the form
    /// `meshslam_slam::LaserScanInput` treats as "no return").
    pub fn ranges_m(&self) -> Vec<f32> {
        (0..self.ranges.len())
            .map(|i| self.range_m(i).unwrap_or(f32::INFINITY))
            .collect()
    }
}

impl Message for LaserScan {
    const KIND: MessageKind = MessageKind::LaserScan;

    fn validate(&self) -> Result<(), WireError> {
        in_range("angle_min_rad", self.angle_min_rad, -TAU, TAU)?;
        finite("angle_increment_rad", self.angle_increment_rad)?;
        if self.angle_increment_rad == 0.0 {
            return Err(WireError::invalid("angle_increment_rad", "is zero"));
        }
        in_range("range_max_m", self.range_max_m, f32::MIN_POSITIVE, 1000.0)?;
        in_range("range_step_m", self.range_step_m, 1e-6, self.range_max_m)?;
        if self.ranges.is_empty() {
            return Err(WireError::invalid("ranges", "no beams"));
        }
        max_len("ranges", self.ranges.len(), MAX_SCAN_BEAMS)?;
        let span = self.angle_increment_rad.abs() * (self.ranges.len() - 1) as f32;
        if span > TAU * 1.001 {
            return Err(WireError::invalid(
                "angle_increment_rad",
                format!("beams span {span} rad, more than a full turn"),
            ));
        }
        let limit = self.range_max_m + self.range_step_m;
        if let Some((i, &q)) = self
            .ranges
            .iter()
            .enumerate()
            .find(|(_, q)| f32::from(**q) * self.range_step_m > limit)
        {
            return Err(WireError::invalid(
                "ranges",
                format!("beam {i} ({q} steps) is beyond range_max_m"),
            ));
        }
        Ok(())
    }
}

/// Wheel odometry: the robot's pose in its drifting odometry frame, and its twist.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub x_m: f32,
    pub y_m: f32,
    pub theta_rad: f32,
    pub v_mps: f32,
    pub omega_radps: f32,
}

impl Message for Odometry {
    const KIND: MessageKind = MessageKind::Odometry;

    fn validate(&self) -> Result<(), WireError> {
        finite("x_m", self.x_m)?;
        finite("y_m", self.y_m)?;
        finite("theta_rad", self.theta_rad)?;
        finite("v_mps", self.v_mps)?;
        finite("omega_radps", self.omega_radps)
    }
}

/// Gyro yaw rate about the robot's z axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gyro {
    pub yaw_rate_radps: f32,
}

impl Message for Gyro {
    const KIND: MessageKind = MessageKind::Gyro;

    fn validate(&self) -> Result<(), WireError> {
        finite("yaw_rate_radps", self.yaw_rate_radps)
    }
}

/// Most transducers a sonar message may carry.
pub const MAX_SONARS: usize = 64;

/// One transducer's mounting on the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SonarMount {
    pub x_m: f32,
    pub y_m: f32,
    pub theta_rad: f32,
}

/// Where the transducers sit, in the robot frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SonarLayout {
    /// `count` transducers evenly spaced on a circle of `radius_m`, the first at bearing
    /// `first_rad`, each next one `spacing_rad` further, each pointing outwards.
    Ring {
        count: u16,
        radius_m: f32,
        first_rad: f32,
        spacing_rad: f32,
    },
    /// Any other arrangement (e.g. a Pioneer's front and rear arrays), one mount a reading.
    Explicit(Vec<SonarMount>),
}

impl SonarLayout {
    pub fn count(&self) -> usize {
        match self {
            SonarLayout::Ring { count, .. } => usize::from(*count),
            SonarLayout::Explicit(m) => m.len(),
        }
    }

    /// Mount of transducer `i` (`None` past the end).
    pub fn mount(&self, i: usize) -> Option<SonarMount> {
        match self {
            SonarLayout::Ring {
                count,
                radius_m,
                first_rad,
                spacing_rad,
            } => (i < usize::from(*count)).then(|| {
                let theta_rad = first_rad + spacing_rad * i as f32;
                SonarMount {
                    x_m: radius_m * theta_rad.cos(),
                    y_m: radius_m * theta_rad.sin(),
                    theta_rad,
                }
            }),
            SonarLayout::Explicit(m) => m.get(i).copied(),
        }
    }
}

/// A ring of sonar ranges in millimetres, `0` meaning no echo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sonar {
    pub range_max_m: f32,
    /// Full opening angle of each transducer's cone.
    pub beam_width_rad: f32,
    pub layout: SonarLayout,
    pub ranges_mm: Vec<u16>,
}

impl Sonar {
    /// Range of transducer `i` in metres; `None` for no echo or past the end.
    pub fn range_m(&self, i: usize) -> Option<f32> {
        match self.ranges_mm.get(i) {
            Some(&mm) if mm > 0 => Some(f32::from(mm) * 0.001),
            _ => None,
        }
    }

    /// Converts metres to millimetres; non-finite, `<= 0` or `>= range_max_m` is no echo.
    pub fn mm_from_m(range_m: f32, range_max_m: f32) -> u16 {
        if range_m.is_finite() && range_m > 0.0 && range_m < range_max_m {
            ((range_m * 1000.0).round() as u16).max(1)
        } else {
            0
        }
    }
}

impl Message for Sonar {
    const KIND: MessageKind = MessageKind::Sonar;

    fn validate(&self) -> Result<(), WireError> {
        in_range("range_max_m", self.range_max_m, f32::MIN_POSITIVE, 65.535)?;
        in_range("beam_width_rad", self.beam_width_rad, 0.0, TAU)?;
        max_len("ranges_mm", self.ranges_mm.len(), MAX_SONARS)?;
        match &self.layout {
            SonarLayout::Ring {
                radius_m,
                first_rad,
                spacing_rad,
                ..
            } => {
                non_negative("layout.radius_m", *radius_m)?;
                finite("layout.first_rad", *first_rad)?;
                finite("layout.spacing_rad", *spacing_rad)?;
            }
            SonarLayout::Explicit(mounts) => {
                for m in mounts {
                    finite("layout.x_m", m.x_m)?;
                    finite("layout.y_m", m.y_m)?;
                    finite("layout.theta_rad", m.theta_rad)?;
                }
            }
        }
        if self.layout.count() != self.ranges_mm.len() {
            return Err(WireError::invalid(
                "ranges_mm",
                format!(
                    "{} readings for {} transducers",
                    self.ranges_mm.len(),
                    self.layout.count()
                ),
            ));
        }
        let max_mm = self.range_max_m * 1000.0 + 1.0;
        if self.ranges_mm.iter().any(|&mm| f32::from(mm) > max_mm) {
            return Err(WireError::invalid(
                "ranges_mm",
                "a reading is beyond range_max_m",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_quantisation_and_no_return() {
        let r = [
            0.5,
            3.25,
            f32::INFINITY,
            f32::NAN,
            -1.0,
            0.0,
            29.99,
            30.0,
            31.0,
        ];
        let s = LaserScan::from_ranges_m(-1.5, 0.01, 30.0, &r).unwrap();
        assert!((s.range_step_m - 30.0 / 16383.0).abs() < 1e-9);
        for (i, &want) in r.iter().enumerate() {
            match s.range_m(i) {
                Some(got) => assert!((got - want).abs() <= s.range_step_m / 2.0 + 1e-5),
                None => assert!(!(want > 0.0 && want < 30.0), "beam {i} lost"),
            }
        }
        assert_eq!(s.range_m(99), None);
        assert!(s.ranges.iter().all(|&q| q <= MAX_RANGE_STEPS));
        let short = LaserScan::from_ranges_m(0.0, 0.01, 5.6, &[1.234]).unwrap();
        assert_eq!(short.range_step_m, MIN_RANGE_STEP_M);
        assert_eq!(short.ranges, vec![1234]);
        assert!((short.angle_rad(0)).abs() < 1e-9);
        assert!((short.ranges_m()[0] - 1.234).abs() < 1e-6);
    }

    #[test]
    fn scan_validation() {
        let ok = LaserScan::from_ranges_m(-1.5, 0.01, 30.0, &[1.0, 2.0]).unwrap();
        let mut s = ok.clone();
        s.angle_increment_rad = 0.0;
        assert!(s.validate().is_err());
        let mut s = ok.clone();
        s.ranges = vec![];
        assert!(s.validate().is_err());
        let mut s = ok.clone();
        s.ranges = vec![16_383, 17_000];
        assert!(s.validate().is_err());
        let mut s = ok.clone();
        s.angle_increment_rad = 7.0;
        assert!(s.validate().is_err());
        let mut s = ok;
        s.range_step_m = 0.0;
        assert!(s.validate().is_err());
        assert!(LaserScan::from_ranges_m(0.0, 0.01, 0.0, &[1.0]).is_err());
    }

    #[test]
    fn sonar_layouts() {
        let s = crate::samples::sonar_ring_16();
        s.validate().unwrap();
        let m = s.layout.mount(4).unwrap();
        assert!((m.theta_rad - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((m.y_m - 0.22).abs() < 1e-6);
        assert!(s.layout.mount(16).is_none());
        assert_eq!(s.range_m(4), None);
        assert_eq!(Sonar::mm_from_m(6.0, 5.0), 0);
        let mut bad = s.clone();
        bad.ranges_mm.pop();
        assert!(bad.validate().is_err());
        let mut bad = s;
        bad.ranges_mm[0] = 6000;
        assert!(bad.validate().is_err());
    }
}
