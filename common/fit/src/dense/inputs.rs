//! What a frame gives the fit (depth, labels, joint estimates, camera pose), its prior, and the
//! external camera's correction.

use armpose_robot::{Intrinsics, JointObservation};
use nalgebra::{DMatrix, Isometry3, UnitQuaternion, Vector3};

/// A depth frame: millimetres, row-major, 0 = no return, with its pinhole intrinsics (pixel
/// centres at integer coordinates).
#[derive(Debug, Clone, Copy)]
pub struct DepthImage<'a> {
    pub camera: Intrinsics,
    pub depth_mm: &'a [u16],
}

/// The classified grid of a frame: one label per `stride`-th pixel of every `stride`-th row
/// (label-image values: `armpose_robot::label`).
#[derive(Debug, Clone, Copy)]
pub struct LabelGrid<'a> {
    pub width: u32,
    pub height: u32,
    pub stride: u32,
    pub labels: &'a [u8],
}

/// What one frame gives the fit.
#[derive(Debug, Clone, Copy)]
pub struct FitFrame<'a> {
    pub depth: DepthImage<'a>,
    pub labels: LabelGrid<'a>,
    /// The vote stage's joint estimates (`robot.parts.estimated` order, camera frame).
    pub estimates: &'a [Option<JointObservation>],
    /// The camera in the robot's base frame; required when the robot carries no camera link.
    pub camera_pose: Option<&'a Isometry3<f64>>,
}

/// The prior: its centre and standard deviation per fitted parameter. The parameters are the
/// actuated joints (the encoder prior) and, to fit an external camera's pose as well, the
/// camera's 6 corrections after them ([`CAMERA_PARAMETERS`]; without them the recorded camera
/// pose is taken as exact).
#[derive(Debug, Clone, Copy)]
pub struct Prior<'a> {
    pub centre: &'a [f64],
    pub sigma: &'a [f64],
    /// The prior's full information matrix (inverse covariance, parameters x parameters), when
    /// the errors are correlated (a tracked bias); `sigma` then serves the plausibility check only.
    pub information: Option<&'a DMatrix<f64>>,
}

/// Parameters of an external camera's correction `c`: translation x, y, z (metres), then rotation
/// vector x, y, z (radians), in the camera frame; the camera is at `recorded * exp(c)`.
pub const CAMERA_PARAMETERS: usize = 6;

/// The camera pose `recorded * exp(c)` for a correction `c` ([`CAMERA_PARAMETERS`] values).
pub fn corrected_camera(recorded: &Isometry3<f64>, c: &[f64]) -> Isometry3<f64> {
    recorded
        * Isometry3::from_parts(
            Vector3::new(c[0], c[1], c[2]).into(),
            UnitQuaternion::from_scaled_axis(Vector3::new(c[3], c[4], c[5])),
        )
}
