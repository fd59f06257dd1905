//! The robot model fitted to the depth image (beyond the paper): a dense, DART-style fit of the
//! joint configuration to the robot's depth pixels, started from the joint-estimate correction,
//! and the encoders' bias learned over frames.
//!
//! - [`sdf`]: per-link signed-distance grids, built once from the URDF geometry.
//! - [`dense`]: the per-frame fit (point-to-plane, free space, joint estimates, encoder prior).
//! - [`track`]: the per-joint encoder bias, filtered across frames.

pub mod dense;
pub mod error;
pub mod sdf;
pub mod track;

pub use dense::{
    DenseFit, DenseParams, DenseResult, DenseStatus, DepthImage, FitFrame, LabelGrid, Prior,
};
pub use error::FitError;
pub use sdf::{GridParams, SdfGrid};
pub use track::{BiasParams, BiasTracker};
