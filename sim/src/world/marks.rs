//! What a world holds besides its cells: home and dock points, objects of interest (what
//! the camera looks for) and danger zones. Stored in the world's TOML sidecar.

use meshslam_slam::Pose2;
use serde::{Deserialize, Serialize};

/// The marks of a world. `home` is where robots start and return to; `starts`, when
/// given, are the first robots' start poses (else `super::starts::deploy` puts them
/// abreast at home).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Marks {
    pub home: Pose2,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub starts: Vec<Pose2>,
    #[serde(default)]
    pub docks: Vec<Pose2>,
    #[serde(default)]
    pub objects: Vec<ObjectOfInterest>,
    #[serde(default)]
    pub danger_zones: Vec<DangerZone>,
}

impl Marks {
    /// Only a home point.
    #[must_use]
    pub fn home_only(home: Pose2) -> Self {
        Self {
            home,
            starts: Vec::new(),
            docks: Vec::new(),
            objects: Vec::new(),
            danger_zones: Vec::new(),
        }
    }
}

pub use meshslam_slam::ooi::ObjectKind;

/// An object of interest: an upright cylinder the camera sees as an elliptical blob.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectOfInterest {
    /// Unique within the world (ground truth for scoring; robots never see it).
    pub id: u32,
    pub kind: ObjectKind,
    pub x_m: f64,
    pub y_m: f64,
    /// Footprint radius: the object's apparent width is `2 * radius_m`.
    pub radius_m: f64,
    /// Height above the floor of the object's top (its bottom is on the floor).
    pub height_m: f64,
}

/// An axis-aligned area robots should avoid (unstable ceiling, fire, gas).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DangerZone {
    pub label: String,
    pub min_x_m: f64,
    pub min_y_m: f64,
    pub max_x_m: f64,
    pub max_y_m: f64,
}

impl DangerZone {
    #[must_use]
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        (self.min_x_m..=self.max_x_m).contains(&x_m) && (self.min_y_m..=self.max_y_m).contains(&y_m)
    }
}
