//! The robot model fitted to the depth image (beyond the paper): a dense, DART-style fit of the
//! joint configuration to the robot's depth pixels, started from the joint-estimate correction,
//! and the encoders' bias learned over frames.
//!
//! - [`sdf`]: per-link signed-distance grids, built once from the URDF geometry.
//! - [`dense`]: the per-frame fit (point-to-plane, free space, joint estimates, encoder prior).
//! - [`track`]: the per-joint encoder bias, filtered across frames.
//! - [`estimator`]: the three together, as the kinematics stage and `armpose eval` run them.

pub mod dense;
pub mod error;
pub mod estimator;
pub mod sdf;
pub mod track;

pub use dense::{
    CAMERA_PARAMETERS, DenseFit, DenseParams, DenseResult, DenseStatus, DepthImage, FitFrame,
    LabelGrid, Prior, corrected_camera,
};
pub use error::FitError;
pub use estimator::{Estimate, EstimatorParams, FrameInput, Mode, PoseEstimator, Source};
pub use sdf::{GridParams, SdfGrid};
pub use track::{BiasParams, BiasTracker};
