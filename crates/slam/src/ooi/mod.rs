//! Objects of interest (victims, hazards) seen by a camera, as in the origin paper: the
//! blob's edge points are fitted with a direct least-squares ellipse ([`fit_ellipse`]),
//! the ellipse becomes a map position with a covariance ([`locate`]), and the master keeps
//! one de-duplicated [`OoiRegistry`] of what all robots saw.

mod ellipse;
mod locate;
mod registry;

pub use ellipse::{Ellipse, FitError, fit_ellipse};
pub use locate::{CameraIntrinsics, LocateError, LocateNoise, OoiEstimate, locate};
pub use registry::{OoiObservation, OoiRegistry, OoiTrack, RegistryOutcome};

use serde::{Deserialize, Serialize};

/// What an object of interest is (the camera's classifier tells the kinds apart).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// A person to be found.
    Victim,
    /// A hazard marker (gas cylinder, fire extinguisher, warning sign).
    Hazard,
}
