//! Landmark SLAM: FastSLAM with one 2x2 EKF per landmark per particle (the origin paper's
//! landmark variant, Eqs. 14-27; Montemerlo et al. 2002/2003).
//!
//! Input is a velocity stream `(v, ω)` and batches of range-bearing observations of
//! landmarks with known identity (e.g. MR.CLAM barcodes). Every particle holds a pose, a
//! path (shared with its ancestors) and one Gaussian per landmark; landmark estimates are
//! shared between particles after resampling (`Arc` per landmark, copied on update).
//!
//! Motion between two sampling instants is accumulated once, as a mean relative motion and
//! its covariance in the frame of the pose at the previous sampling instant, which is the
//! same for every particle (see [`motion`]). At an observation the filter samples each
//! particle's pose either from that motion Gaussian (FastSLAM 1.0) or from the motion
//! Gaussian conditioned on the observations of already-mapped landmarks (FastSLAM 2.0,
//! the default), updates the landmark EKFs, weights the particle by the innovation
//! likelihood and resamples (systematic, seeded) when the effective sample size is low.
//!
//! Pure: no I/O, no clock; all randomness comes from the seed given to [`FastSlam::new`].

pub mod ekf;
pub mod error;
pub mod filter;
pub mod measurement;
pub mod motion;
pub mod options;
pub mod path;
pub mod resample;
pub mod shared;

pub use ekf::LandmarkEstimate;
pub use error::LandmarkError;
pub use filter::{FastSlam, FilterStats, LandmarkMapEntry, UpdateReport};
pub use measurement::RangeBearing;
pub use motion::VelocityInput;
pub use options::{LandmarkSlamOptions, MeasurementNoise, MotionNoise, Proposal};
pub use path::PathPoint;
pub use shared::{FusionRule, Received, RemoteLandmarks};
