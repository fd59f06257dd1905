//! The outcome of a fit: the verdict ([`DenseStatus`]) and the fitted values ([`DenseResult`]).

use armpose_robot::JointConfig;
use nalgebra::{DMatrix, Isometry3};

use super::CAMERA_PARAMETERS;

/// The verdict on a fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DenseStatus {
    /// The final residuals are plausible: the configuration explains the depth pixels.
    Accepted,
    /// Too few robot pixels with depth: not tried (the start is returned).
    TooFewPoints,
    /// Too few points near the model, or their distance too large, at the end.
    PoorFit,
    /// A joint ended implausibly far from the prior.
    Implausible,
}

impl DenseStatus {
    /// A short lower-case description, for logs and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            DenseStatus::Accepted => "accepted",
            DenseStatus::TooFewPoints => "too few robot pixels",
            DenseStatus::PoorFit => "residuals too large",
            DenseStatus::Implausible => "implausible joint change",
        }
    }
}

/// The result of one fit.
#[derive(Debug, Clone)]
pub struct DenseResult {
    /// The fitted configuration (actuated order, within the limits); the start when the fit was
    /// not tried.
    pub config: JointConfig,
    pub status: DenseStatus,
    /// Observed points used.
    pub points: usize,
    /// Share of the points within `2 huber_m` of the model at the end.
    pub inlier_fraction: f64,
    /// RMS distance of those points to the model at the end, metres.
    pub rms_m: f64,
    /// Surface samples that the free-space term penalised at the end.
    pub free_space_hits: usize,
    /// Cost evaluations done.
    pub evaluations: u32,
    /// The external camera's fitted correction ([`CAMERA_PARAMETERS`] values; zeros when the
    /// camera was not fitted).
    pub camera: [f64; CAMERA_PARAMETERS],
    /// The external camera's fitted pose, when the robot carries none.
    pub camera_pose: Option<Isometry3<f64>>,
    /// Per parameter (as the prior's), the standard deviation that the image alone (points, free
    /// space and estimates, without the prior) gives it at the end; infinite for joints it does
    /// not see.
    pub data_sigma: Vec<f64>,
    /// The posterior information matrix (image and prior, parameters x parameters; zero rows for
    /// joints the fit does not adjust) at the end.
    pub information: DMatrix<f64>,
    /// With [`DenseStatus::Implausible`], the parameter (an index into `Robot::actuated`, or
    /// beyond for the camera's) that moved too far.
    pub implausible_joint: Option<usize>,
}

impl Default for DenseResult {
    fn default() -> Self {
        DenseResult {
            config: JointConfig(Vec::new()),
            status: DenseStatus::TooFewPoints,
            points: 0,
            inlier_fraction: 0.0,
            rms_m: 0.0,
            free_space_hits: 0,
            evaluations: 0,
            camera: [0.0; CAMERA_PARAMETERS],
            camera_pose: None,
            data_sigma: Vec::new(),
            information: DMatrix::zeros(0, 0),
            implausible_joint: None,
        }
    }
}
