//! The dense fit's settings ([`DenseParams`]), their defaults and their check.

use crate::error::FitError;
use crate::sdf::GridParams;

/// Settings of the dense fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DenseParams {
    /// Observed robot points used at most (an even subsample of the robot pixels).
    pub max_points: usize,
    /// Cost evaluations (one per Gauss-Newton step tried) per fit: the fixed budget.
    pub evaluations: u32,
    /// For the first third of the budget the Huber and outlier distances are this many times
    /// larger (coarse to fine: a start several centimetres off still feels every point).
    pub coarse_scale: f64,
    /// Points are associated with links afresh every this many evaluations (and after a change of
    /// the coarse scale); in between, each keeps its link (an ICP round).
    pub associate_every: u32,
    /// A step's largest joint change at most (radians; a longer step is shortened): the
    /// linearisation holds only so far, and the association changes with the pose.
    pub max_step_rad: f64,
    /// A step's largest move of an external camera at most, metres.
    pub max_step_m: f64,
    /// Expected distance of an observed point from the model surface, metres (sensor noise).
    pub point_sigma_m: f64,
    /// Residuals beyond this (metres) are weighed linearly (Huber loss).
    pub huber_m: f64,
    /// Points farther than this from every link are not the robot's (metres).
    pub outlier_m: f64,
    /// A robot pixel is used only when at least this many of its 8 neighbours on the label
    /// grid have its label (0: every robot pixel).
    pub min_label_agreement: u32,
    /// A point goes to a link of another part than its label only when that link is nearer
    /// than the labelled part's by more than this (metres): the labels are a hint, not the
    /// association.
    pub label_hint_m: f64,
    /// The observed points count as this many independent measurements together, however many
    /// there are (neighbouring pixels' noise is correlated).
    pub effective_points: f64,
    /// Weight of the free-space term against the observed points (0 turns it off).
    pub free_space_weight: f64,
    /// Surface samples over all links for the free-space term.
    pub surface_samples: usize,
    /// A model point within this depth (metres) of the observed surface is consistent with it.
    pub depth_tolerance_m: f64,
    /// Depth pixels on the robot's static links (its base) used at most when an external camera
    /// is fitted: whatever their label (the classifier sees a static link as background), the
    /// pixels around where the base is seen, kept when near its surface.
    pub static_points: usize,
    /// Of those, pixels lower than this above the static links' lowest point (metres, the
    /// base frame's z up) are taken for what the robot stands on, and left out.
    pub floor_clearance_m: f64,
    /// Expected error of a joint estimate, metres: the weak term that keeps the right basin.
    pub estimate_sigma_m: f64,
    /// Cauchy scale of the joint-estimate residuals, metres.
    pub estimate_robust_m: f64,
    /// Fewer usable points than this: the fit is not tried.
    pub min_points: usize,
    /// A fit whose points lie within `2 huber_m` of the model less often than this is rejected.
    pub min_inlier_fraction: f64,
    /// A fit whose inliers' RMS distance exceeds this (metres) is rejected.
    pub max_rms_m: f64,
    /// A fit that moves a joint farther than this many prior sigmas (each at least
    /// `plausible_sigma_rad`) from the prior's centre is rejected.
    pub max_prior_sigmas: f64,
    /// The least sigma of the plausibility check, radians: a prior made narrow by frames of
    /// tracking must not turn a joint re-homed since into a rejection for good.
    pub plausible_sigma_rad: f64,
    /// The least sigma of the plausibility check of an external camera's translation, metres.
    pub plausible_sigma_m: f64,
    /// The distance grids.
    pub grid: GridParams,
}

impl Default for DenseParams {
    fn default() -> Self {
        DenseParams {
            max_points: 1000,
            evaluations: 40,
            max_step_rad: 0.05,
            max_step_m: 0.01,
            associate_every: 1,
            coarse_scale: 2.0,
            point_sigma_m: 0.004,
            huber_m: 0.01,
            outlier_m: 0.04,
            min_label_agreement: 7,
            label_hint_m: 0.03,
            effective_points: 1000.0,
            free_space_weight: 0.5,
            surface_samples: 2000,
            depth_tolerance_m: 0.03,
            static_points: 300,
            floor_clearance_m: 0.03,
            estimate_sigma_m: 0.05,
            estimate_robust_m: 0.05,
            min_points: 80,
            min_inlier_fraction: 0.5,
            max_rms_m: 0.015,
            max_prior_sigmas: 6.0,
            plausible_sigma_rad: 3f64.to_radians(),
            plausible_sigma_m: 0.005,
            grid: GridParams::default(),
        }
    }
}

impl DenseParams {
    pub(super) fn check(&self) -> Result<(), FitError> {
        let positive = [
            ("point_sigma_m", self.point_sigma_m),
            ("huber_m", self.huber_m),
            ("max_step_rad", self.max_step_rad),
            ("max_step_m", self.max_step_m),
            ("floor_clearance_m", self.floor_clearance_m),
            ("plausible_sigma_m", self.plausible_sigma_m),
            ("coarse_scale", self.coarse_scale),
            ("outlier_m", self.outlier_m),
            ("label_hint_m", self.label_hint_m),
            ("effective_points", self.effective_points),
            ("depth_tolerance_m", self.depth_tolerance_m),
            ("estimate_sigma_m", self.estimate_sigma_m),
            ("estimate_robust_m", self.estimate_robust_m),
            ("max_rms_m", self.max_rms_m),
            ("max_prior_sigmas", self.max_prior_sigmas),
            ("plausible_sigma_rad", self.plausible_sigma_rad),
            ("grid.voxel_m", self.grid.voxel_m),
            ("grid.margin_m", self.grid.margin_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(FitError::Params {
                    name,
                    message: format!("must be positive and finite, got {v}"),
                });
            }
        }
        if !(self.free_space_weight.is_finite() && self.free_space_weight >= 0.0) {
            return Err(FitError::Params {
                name: "free_space_weight",
                message: format!(
                    "must be finite and not negative, got {}",
                    self.free_space_weight
                ),
            });
        }
        if self.min_label_agreement > 8 {
            return Err(FitError::Params {
                name: "min_label_agreement",
                message: format!(
                    "counts the 8 neighbours of a pixel: at most 8, got {}",
                    self.min_label_agreement
                ),
            });
        }
        if !(0.0..=1.0).contains(&self.min_inlier_fraction) {
            return Err(FitError::Params {
                name: "min_inlier_fraction",
                message: format!("must be within 0..1, got {}", self.min_inlier_fraction),
            });
        }
        if self.max_points == 0 || self.evaluations == 0 || self.associate_every == 0 {
            return Err(FitError::Params {
                name: "max_points / evaluations / associate_every",
                message: "must be at least 1".into(),
            });
        }
        if self.grid.margin_m < self.outlier_m {
            return Err(FitError::Params {
                name: "grid.margin_m",
                message: format!(
                    "must reach at least outlier_m ({} m), got {} m",
                    self.outlier_m, self.grid.margin_m
                ),
            });
        }
        Ok(())
    }
}
