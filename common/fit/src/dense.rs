//! The dense fit: the joint configuration whose model surface explains the robot's depth pixels.
//!
//! Cost over the adjusted joints `theta`, minimised by damped Gauss-Newton (Levenberg-Marquardt)
//! with a fixed budget of cost evaluations, re-associating every evaluation:
//!
//! ```text
//! F(theta) = 1/2 sum_i  w_d  huber(sdf_L(i)(x_i))                 observed robot points
//!          + 1/2 sum_s  w_f  huber(dt(pi(s)) z_s / f)              model surface seen as free space
//!          + 1/2 sum_j  c_j  cauchy(|p_j(theta) - p_hat_j|) / s_e^2 joint estimates (weak)
//!          + 1/2 sum_k  (theta_k - mu_k)^2 / sigma_k^2            encoder prior
//! ```
//!
//! - Observed points: robot-labelled pixels back-projected to 3D, each associated with the link
//!   whose signed-distance grid gives it the smallest distance at the current pose (the labels
//!   choose the pixels, not the link); points farther than `outlier_m` from every link count a
//!   constant cost (they are not the robot's). A pixel whose label most of its neighbours do not
//!   share is not used: part borders and objects the forest has never seen (something in front of
//!   the arm) come out as a speckle of parts, which would pull the arm onto them. The residual is
//!   the point's signed distance (point-to-plane to first order), its Jacobian `-n . v(x)`, the
//!   surface normal against the velocity that the joints give a point of the link at `x`,
//!   relative to the camera.
//! - Free space (the "negative information" of DART-style trackers): points sampled once on each
//!   link's surface are projected into the image; one that faces the camera and lands on a pixel
//!   that saw something farther away (not the robot, not hidden behind a nearer surface) costs its
//!   image distance to the nearest robot pixel, in metres at its depth. This pulls the model's
//!   silhouette into the observed one and keeps an arm from being fitted into a wall.
//! - The joint estimates of the vote stage keep the fit in the right basin; the encoder prior
//!   (centred on the encoders, or the encoders plus a learned bias) holds joints that the image
//!   does not see.
//!
//! - An external camera (one the robot does not carry) has a recorded pose that a calibration left
//!   off by millimetres and a fraction of a degree. Given a prior for it, the fit adjusts it too:
//!   six more unknowns `c` (translation in metres, then rotation vector in radians, both in the
//!   camera frame), the camera being at `recorded * exp(c)`. What tells the camera's motion from
//!   the joints' is the robot's static links (its base), whose pixels (labelled body) then join
//!   the observed points.
//!
//! The fit ends after `evaluations` cost evaluations whatever happens, so that its time is bounded
//! and its result is deterministic for a given frame. Its verdict ([`DenseStatus`]) says whether
//! the final residuals are plausible.

use std::sync::Arc;

use armpose_robot::Intrinsics;
use armpose_robot::{Forward, JointConfig, JointId, JointKind, JointObservation, LinkId, Robot};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};

use crate::error::FitError;
use crate::sdf::{GridParams, SdfGrid, robot_grids};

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
    fn check(&self) -> Result<(), FitError> {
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

/// One joint's share in the velocity of a link's points relative to the camera.
#[derive(Debug, Clone, Copy)]
struct ChainTerm {
    joint: JointId,
    /// Index into the unknowns.
    unknown: usize,
    /// +1 (moves the link), -1 (moves the camera), times a mimic's multiplier.
    coef: f64,
    rotational: bool,
}

/// A point sampled on a link's surface, in the link frame.
#[derive(Debug, Clone, Copy)]
struct SurfaceSample {
    link: LinkId,
    point: Point3<f64>,
    normal: Vector3<f64>,
}

/// The dense fit of one robot, built once (its distance grids take a moment) and reused for
/// every frame without allocating.
#[derive(Debug, Clone)]
pub struct DenseFit {
    robot_name: String,
    n_actuated: usize,
    params: DenseParams,
    grids: Arc<Vec<Option<SdfGrid>>>,
    /// Links with a grid.
    grid_links: Vec<LinkId>,
    /// Per link, the joints that move it relative to the camera.
    chains: Vec<Vec<ChainTerm>>,
    /// Per link, the unknowns in its chain (sorted, unique).
    touched: Vec<Vec<usize>>,
    /// The adjusted joints, as indices into `Robot::actuated`; the camera's unknowns (for a robot
    /// that carries none) follow them in the solver's vectors.
    unknowns: Vec<usize>,
    /// [`CAMERA_PARAMETERS`] for a robot that carries no camera, else 0.
    n_camera: usize,
    /// Per link, whether no joint moves it (its pixels place an external camera).
    static_links: Vec<bool>,
    limits: Vec<Option<(f64, f64)>>,
    samples: Vec<SurfaceSample>,
    /// Per link, its label-image value.
    link_labels: Vec<u8>,
    /// Per link, its grid's bounding sphere in the link frame: centre and squared radius.
    spheres: Vec<(Point3<f64>, f64)>,
    camera_link: Option<LinkId>,
    buf: Buffers,
}

#[derive(Debug, Clone)]
struct Buffers {
    fwd: Forward,
    /// Per link, the inverse of its pose as a rotation matrix and a translation.
    link_inv: Vec<(Matrix3<f64>, Vector3<f64>)>,
    /// Per link with a grid, the centre of its grid's bounding sphere in the root frame.
    sphere_centre: Vec<Vector3<f64>>,
    /// Per joint, its motion axis and axis point in the root frame.
    axes: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// The current camera pose: the transpose of its rotation, and its position (root frame).
    cam_rt: Matrix3<f64>,
    cam_t: Vector3<f64>,
    /// Whether the camera's unknowns are adjusted in this fit.
    free_camera: bool,
    /// Observed points, camera frame, with their labels.
    points: Vec<(Vector3<f64>, u8)>,
    /// Per point, the link it was last associated with (`None`: not the robot's).
    assoc: Vec<Option<LinkId>>,
    /// Distance (in grid pixels) of each label-grid pixel to the nearest robot pixel.
    dt: Vec<f32>,
    hess: DMatrix<f64>,
    hess_data: DMatrix<f64>,
    grad: DVector<f64>,
    system: DMatrix<f64>,
    step: DVector<f64>,
    row: DVector<f64>,
    theta: JointConfig,
    trial: JointConfig,
    unit: DVector<f64>,
    /// The current configuration's curvature and gradient, kept while a step is tried.
    saved_hess: DMatrix<f64>,
    saved_hess_data: DMatrix<f64>,
    saved_grad: DVector<f64>,
}

/// What one evaluation found.
#[derive(Debug, Clone, Copy, Default)]
struct Evaluation {
    cost: f64,
    inliers: usize,
    inlier_sq: f64,
    free_space_hits: usize,
}

impl DenseFit {
    /// A dense fit for `robot`: builds every link's distance grid and surface samples.
    pub fn new(robot: &Robot, params: DenseParams) -> Result<DenseFit, FitError> {
        params.check()?;
        let grids = robot_grids(robot, &params.grid)?;
        let grid_links: Vec<LinkId> = (0..robot.links.len())
            .filter(|&l| grids[l].is_some())
            .collect();
        let camera_chain: &[JointId] = robot
            .camera_link
            .map_or(&[][..], |c| robot.ancestors[c].as_slice());
        // The actuated joint (and factor) that drives joint k.
        let driver = |k: JointId| -> Option<(usize, f64)> {
            let joint = &robot.joints[k];
            if joint.kind == JointKind::Fixed {
                return None;
            }
            match (robot.actuated_index[k], joint.mimic) {
                (Some(i), _) => Some((i, 1.0)),
                (None, Some(m)) => robot.actuated_index[m.target].map(|i| (i, m.multiplier)),
                (None, None) => None,
            }
        };
        let mut unknowns: Vec<usize> = Vec::new();
        let raw: Vec<Vec<(JointId, usize, f64)>> = (0..robot.links.len())
            .map(|l| {
                let own = &robot.ancestors[l];
                let mut terms = Vec::new();
                for &k in own.iter().filter(|k| !camera_chain.contains(k)) {
                    if let Some((i, f)) = driver(k) {
                        terms.push((k, i, f));
                    }
                }
                for &k in camera_chain.iter().filter(|k| !own.contains(k)) {
                    if let Some((i, f)) = driver(k) {
                        terms.push((k, i, -f));
                    }
                }
                terms
            })
            .collect();
        for terms in &raw {
            for &(_, i, _) in terms {
                if !unknowns.contains(&i) {
                    unknowns.push(i);
                }
            }
        }
        unknowns.sort_unstable();
        let chains: Vec<Vec<ChainTerm>> = raw
            .iter()
            .map(|terms| {
                terms
                    .iter()
                    .map(|&(k, i, coef)| ChainTerm {
                        joint: k,
                        unknown: unknowns.binary_search(&i).expect("collected above"),
                        coef,
                        rotational: robot.joints[k].kind.is_rotational(),
                    })
                    .collect()
            })
            .collect();
        let n_camera = if robot.camera_link.is_none() {
            CAMERA_PARAMETERS
        } else {
            0
        };
        let n_joints = unknowns.len();
        let touched = chains
            .iter()
            .map(|c| {
                let mut t: Vec<usize> = c.iter().map(|t| t.unknown).collect();
                t.sort_unstable();
                t.dedup();
                t.extend(n_joints..n_joints + n_camera);
                t
            })
            .collect();
        let limits = unknowns.iter().map(|&i| robot.bounded_limits(i)).collect();
        // Surface samples: each link's share of the budget by its surface area (cells).
        let total_cells: usize = grid_links
            .iter()
            .filter_map(|&l| grids[l].as_ref())
            .map(SdfGrid::surface_cells)
            .sum();
        let mut samples = Vec::new();
        for &l in &grid_links {
            let g = grids[l].as_ref().expect("grid link");
            let cells = g.surface_cells();
            if cells == 0 || params.surface_samples == 0 {
                continue;
            }
            let share = (params.surface_samples as f64 * cells as f64 / total_cells as f64)
                .ceil()
                .max(1.0);
            let every = (cells as f64 / share).ceil() as usize;
            samples.extend(
                g.surface_points(every)
                    .into_iter()
                    .map(|(p, n)| SurfaceSample {
                        link: l,
                        point: Point3::from(p),
                        normal: n,
                    }),
            );
        }
        let spheres = grids
            .iter()
            .map(|g| {
                g.as_ref().map_or((Point3::origin(), 0.0), |g| {
                    let (lo, hi) = g.bounds();
                    (
                        Point3::from((lo + hi) * 0.5),
                        (hi - lo).norm_squared() * 0.25,
                    )
                })
            })
            .collect();
        let n = unknowns.len() + n_camera;
        let n_act = robot.actuated.len();
        let static_links = (0..robot.links.len())
            .map(|l| robot.ancestors[l].iter().all(|&k| driver(k).is_none()))
            .collect();
        Ok(DenseFit {
            robot_name: robot.name.clone(),
            n_actuated: n_act,
            buf: Buffers {
                fwd: Forward::for_robot(robot),
                link_inv: vec![(Matrix3::identity(), Vector3::zeros()); robot.links.len()],
                sphere_centre: vec![Vector3::zeros(); robot.links.len()],
                axes: vec![(Vector3::zeros(), Vector3::zeros()); robot.joints.len()],
                cam_rt: Matrix3::identity(),
                cam_t: Vector3::zeros(),
                free_camera: false,
                points: Vec::with_capacity(params.max_points),
                assoc: Vec::with_capacity(params.max_points),
                dt: Vec::new(),
                hess: DMatrix::zeros(n, n),
                hess_data: DMatrix::zeros(n, n),
                grad: DVector::zeros(n),
                system: DMatrix::zeros(n, n),
                step: DVector::zeros(n),
                row: DVector::zeros(n),
                theta: JointConfig(vec![0.0; n_act]),
                trial: JointConfig(vec![0.0; n_act]),
                unit: DVector::zeros(n),
                saved_hess: DMatrix::zeros(n, n),
                saved_hess_data: DMatrix::zeros(n, n),
                saved_grad: DVector::zeros(n),
            },
            params,
            grids,
            grid_links,
            chains,
            touched,
            unknowns,
            n_camera,
            static_links,
            limits,
            samples,
            link_labels: (0..robot.links.len())
                .map(|l| robot.parts.link_label(l))
                .collect(),
            spheres,
            camera_link: robot.camera_link,
        })
    }

    /// The settings.
    pub fn params(&self) -> &DenseParams {
        &self.params
    }

    /// The joints the fit adjusts, as indices into `Robot::actuated`.
    pub fn unknowns(&self) -> &[usize] {
        &self.unknowns
    }

    /// Surface samples of the free-space term, over all links.
    pub fn surface_samples(&self) -> usize {
        self.samples.len()
    }

    /// Cells in all distance grids.
    pub fn grid_cells(&self) -> usize {
        self.grids.iter().flatten().map(SdfGrid::cells).sum()
    }

    /// Bytes of all distance grids.
    pub fn grid_bytes(&self) -> usize {
        self.grids.iter().flatten().map(SdfGrid::bytes).sum()
    }

    /// Fits the robot to `frame`, starting from `start` (for example the joint-estimate
    /// correction), with the encoder prior `prior`. Errors (nothing written to `out`): wrong
    /// lengths or sizes, non-finite inputs, a missing camera pose, another robot.
    pub fn fit_into(
        &mut self,
        robot: &Robot,
        frame: &FitFrame<'_>,
        start: &JointConfig,
        prior: &Prior<'_>,
        out: &mut DenseResult,
    ) -> Result<(), FitError> {
        let budget = self.params.evaluations;
        self.fit_with_budget(robot, frame, start, prior, budget, out)
    }

    /// [`DenseFit::fit_into`] with another budget of cost evaluations (for example fewer from a
    /// start as close as the previous frame's pose).
    pub fn fit_with_budget(
        &mut self,
        robot: &Robot,
        frame: &FitFrame<'_>,
        start: &JointConfig,
        prior: &Prior<'_>,
        evaluations: u32,
        out: &mut DenseResult,
    ) -> Result<(), FitError> {
        let evaluations = evaluations.max(1);
        self.check_input(robot, frame, start, prior)?;
        let recorded = match (self.camera_link, frame.camera_pose) {
            (Some(_), _) => None,
            (None, Some(p)) => Some(*p),
            (None, None) => {
                return Err(FitError::Input(format!(
                    "robot '{}' carries no camera: the camera pose is needed",
                    robot.name
                )));
            }
        };
        let n_act = self.n_actuated;
        let n_params = prior.centre.len();
        let free_camera = n_params > n_act;
        let n_joints = self.unknowns.len();
        self.buf.free_camera = free_camera;
        let mut camera = [0.0; CAMERA_PARAMETERS];
        if free_camera {
            camera.copy_from_slice(&prior.centre[n_act..]);
        }
        self.collect_points(frame);
        if free_camera && let Some(rec) = &recorded {
            self.collect_static_points(robot, frame, start, &corrected_camera(rec, &camera))?;
        }
        self.buf.assoc.clear();
        self.buf.assoc.resize(self.buf.points.len(), None);
        self.distance_transform(&frame.labels);
        let n_points = self.buf.points.len();
        out.config.0.clear();
        out.config.0.extend_from_slice(&start.0);
        out.camera = camera;
        out.camera_pose = recorded.map(|r| corrected_camera(&r, &camera));
        out.data_sigma.clear();
        out.data_sigma.resize(n_params, f64::INFINITY);
        out.points = n_points;
        out.evaluations = 0;
        out.free_space_hits = 0;
        out.implausible_joint = None;
        out.inlier_fraction = 0.0;
        out.rms_m = 0.0;
        if n_points < self.params.min_points {
            out.status = DenseStatus::TooFewPoints;
            return Ok(());
        }
        let n = n_joints + self.n_camera;
        {
            let theta = &mut self.buf.theta;
            theta.0.copy_from_slice(&start.0);
            for (&i, lim) in self.unknowns.iter().zip(&self.limits) {
                if let Some((lo, hi)) = *lim {
                    theta.0[i] = theta.0[i].clamp(lo, hi);
                }
            }
        }
        let mut theta = std::mem::replace(&mut self.buf.theta, JointConfig(Vec::new()));
        let mut trial = std::mem::replace(&mut self.buf.trial, JointConfig(Vec::new()));
        let mut trial_camera = camera;
        let coarse_until = evaluations / 3;
        let mut scale = if coarse_until > 1 {
            self.params.coarse_scale.max(1.0)
        } else {
            1.0
        };
        let rec = recorded.as_ref();
        let mut current = self.evaluate(robot, frame, &theta, &camera, prior, rec, scale, true)?;
        let mut done = 1;
        let mut associated_at = 0;
        // Marquardt's damping, relative to each joint's own curvature: the head, which moves every
        // point, must not hold back a wrist roll that few points see.
        let lambda_floor = 1e-7;
        let mut lambda = 1e-3;
        while done < evaluations && n > 0 {
            let coarse_ends = scale > 1.0 && done >= coarse_until;
            let round_ends = self.params.associate_every > 1
                && done - associated_at >= self.params.associate_every;
            if coarse_ends || round_ends {
                if coarse_ends {
                    scale = 1.0;
                }
                current = self.evaluate(robot, frame, &theta, &camera, prior, rec, scale, true)?;
                associated_at = done;
                done += 1;
                continue;
            }
            self.solve_step(lambda);
            // The longest move, against what the linearisation allows: joints and the camera's
            // rotation in radians, its translation in metres.
            let step = &self.buf.step;
            let mut ratio = step.rows(0, n_joints).amax() / self.params.max_step_rad;
            if self.n_camera > 0 {
                ratio = ratio
                    .max(step.rows(n_joints, 3).amax() / self.params.max_step_m)
                    .max(step.rows(n_joints + 3, 3).amax() / self.params.max_step_rad);
            }
            if ratio > 1.0 {
                self.buf.step /= ratio;
            }
            trial.0.copy_from_slice(&theta.0);
            for (k, (&i, lim)) in self.unknowns.iter().zip(&self.limits).enumerate() {
                let mut v = theta.0[i] - self.buf.step[k];
                if let Some((lo, hi)) = *lim {
                    v = v.clamp(lo, hi);
                }
                trial.0[i] = v;
            }
            for k in 0..self.n_camera {
                trial_camera[k] = camera[k] - self.buf.step[n_joints + k];
            }
            // The evaluation overwrites the curvature: keep the current one for a retry.
            let buf = &mut self.buf;
            buf.saved_hess.copy_from(&buf.hess);
            buf.saved_hess_data.copy_from(&buf.hess_data);
            buf.saved_grad.copy_from(&buf.grad);
            let every = self.params.associate_every == 1;
            let evaluated = self.evaluate(
                robot,
                frame,
                &trial,
                &trial_camera,
                prior,
                rec,
                scale,
                every,
            )?;
            done += 1;
            if evaluated.cost < current.cost {
                std::mem::swap(&mut theta, &mut trial);
                camera = trial_camera;
                current = evaluated;
                lambda = (lambda * 0.2).max(lambda_floor);
            } else {
                let buf = &mut self.buf;
                buf.hess.copy_from(&buf.saved_hess);
                buf.hess_data.copy_from(&buf.saved_hess_data);
                buf.grad.copy_from(&buf.saved_grad);
                lambda *= 8.0;
            }
        }
        self.data_sigmas(&mut out.data_sigma, free_camera);
        if out.information.nrows() != n_params {
            out.information = DMatrix::zeros(n_params, n_params);
        }
        out.information.fill(0.0);
        // Solver index -> parameter index (joints, then the camera's when it is fitted).
        let param = |u: usize| {
            if u < n_joints {
                Some(self.unknowns[u])
            } else if free_camera {
                Some(n_act + u - n_joints)
            } else {
                None
            }
        };
        for u in 0..n {
            for v in 0..n {
                if let (Some(i), Some(k)) = (param(u), param(v)) {
                    out.information[(i, k)] = self.buf.hess[(u, v)];
                }
            }
        }
        out.config.0.copy_from_slice(&theta.0);
        out.camera = camera;
        out.camera_pose = recorded.map(|r| corrected_camera(&r, &camera));
        out.evaluations = done;
        out.free_space_hits = current.free_space_hits;
        out.inlier_fraction = current.inliers as f64 / n_points as f64;
        out.rms_m = if current.inliers > 0 {
            (current.inlier_sq / current.inliers as f64).sqrt()
        } else {
            f64::INFINITY
        };
        let p = &self.params;
        let value = |i: usize| {
            if i < n_act {
                theta.0[i]
            } else {
                camera[i - n_act]
            }
        };
        let floor = |i: usize| {
            if i >= n_act && i < n_act + 3 {
                p.plausible_sigma_m
            } else {
                p.plausible_sigma_rad
            }
        };
        let far = (0..n).filter_map(param).find(|&i| {
            (value(i) - prior.centre[i]).abs() > p.max_prior_sigmas * prior.sigma[i].max(floor(i))
        });
        out.implausible_joint = far;
        out.status = if out.inlier_fraction < self.params.min_inlier_fraction
            || out.rms_m > self.params.max_rms_m
        {
            DenseStatus::PoorFit
        } else if far.is_some() {
            DenseStatus::Implausible
        } else {
            DenseStatus::Accepted
        };
        self.buf.theta = theta;
        self.buf.trial = trial;
        Ok(())
    }

    fn check_input(
        &self,
        robot: &Robot,
        frame: &FitFrame<'_>,
        start: &JointConfig,
        prior: &Prior<'_>,
    ) -> Result<(), FitError> {
        if robot.name != self.robot_name
            || robot.actuated.len() != self.n_actuated
            || robot.camera_link != self.camera_link
        {
            return Err(FitError::Robot {
                built_for: self.robot_name.clone(),
                got: robot.name.clone(),
            });
        }
        let d = &frame.depth;
        if d.camera.width == 0
            || d.camera.height == 0
            || d.depth_mm.len() != (d.camera.width * d.camera.height) as usize
        {
            return Err(FitError::Input(format!(
                "{} depth values for a {}x{} frame",
                d.depth_mm.len(),
                d.camera.width,
                d.camera.height
            )));
        }
        let intrinsics = [d.camera.fx, d.camera.fy, d.camera.cx, d.camera.cy];
        if !intrinsics.iter().all(|v| v.is_finite()) || d.camera.fx <= 0.0 || d.camera.fy <= 0.0 {
            return Err(FitError::Input(format!(
                "implausible intrinsics fx {} fy {} cx {} cy {}",
                d.camera.fx, d.camera.fy, d.camera.cx, d.camera.cy
            )));
        }
        let l = &frame.labels;
        if l.stride == 0
            || l.labels.len() != (l.width * l.height) as usize
            || l.width.saturating_sub(1) * l.stride >= d.camera.width
            || l.height.saturating_sub(1) * l.stride >= d.camera.height
        {
            return Err(FitError::Input(format!(
                "a {}x{} label grid at stride {} ({} labels) does not fit a {}x{} frame",
                l.width,
                l.height,
                l.stride,
                l.labels.len(),
                d.camera.width,
                d.camera.height
            )));
        }
        if frame.estimates.len() != robot.parts.estimated.len() {
            return Err(FitError::Input(format!(
                "{} joint estimates for {} estimated joints",
                frame.estimates.len(),
                robot.parts.estimated.len()
            )));
        }
        let n_act = self.n_actuated;
        let n_params = prior.centre.len();
        let name = |i: usize| {
            if i < n_act {
                format!("joint '{}'", robot.joints[robot.actuated[i]].name)
            } else {
                format!("camera parameter {}", i - n_act)
            }
        };
        if start.0.len() != n_act {
            return Err(FitError::Input(format!(
                "start: {} values for {} actuated joints",
                start.0.len(),
                n_act
            )));
        }
        if n_params != n_act && n_params != n_act + self.n_camera {
            return Err(FitError::Input(format!(
                "prior centre: {n_params} values for {n_act} actuated joints{}",
                if self.n_camera > 0 {
                    format!(" (or {} with the camera's)", n_act + self.n_camera)
                } else {
                    String::new()
                }
            )));
        }
        if prior.sigma.len() != n_params {
            return Err(FitError::Input(format!(
                "prior sigma: {} values for a prior centre of {n_params}",
                prior.sigma.len()
            )));
        }
        for (what, v) in [
            ("start", &start.0[..]),
            ("prior centre", prior.centre),
            ("prior sigma", prior.sigma),
        ] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(FitError::Input(format!(
                    "{what} of {} is {}",
                    name(i),
                    v[i]
                )));
            }
        }
        if let Some(i) = prior.sigma.iter().position(|&s| s <= 0.0) {
            return Err(FitError::Input(format!(
                "prior sigma of {} is {} (must be positive)",
                name(i),
                prior.sigma[i]
            )));
        }
        if let Some(info) = prior.information
            && (info.nrows() != n_params
                || info.ncols() != n_params
                || info.iter().any(|v| !v.is_finite()))
        {
            return Err(FitError::Input(format!(
                "the prior's information matrix is {}x{} (or not finite) for {n_params} parameters",
                info.nrows(),
                info.ncols(),
            )));
        }
        if let Some(p) = frame.camera_pose {
            let finite = p.translation.vector.iter().all(|v| v.is_finite())
                && p.rotation.coords.iter().all(|v| v.is_finite());
            if !finite {
                return Err(FitError::Input("the camera pose is not finite".into()));
            }
        }
        Ok(())
    }

    /// The robot pixels with depth, back-projected, subsampled to the budget evenly within each
    /// part and with an equal share per part, so that a hand is not outweighed by an upper arm.
    fn collect_points(&mut self, frame: &FitFrame<'_>) {
        let (d, l) = (&frame.depth, &frame.labels);
        let depth_at = |g: usize| {
            let (gx, gy) = (
                (g as u32 % l.width) * l.stride,
                (g as u32 / l.width) * l.stride,
            );
            (gx, gy, d.depth_mm[(gy * d.camera.width + gx) as usize])
        };
        // A pixel whose label few of its 8 neighbours share is speckle (a part border, or an
        // object the forest does not know taken for a mix of parts), not a surface of the robot.
        let min_agree = self.params.min_label_agreement;
        let agrees = |g: usize, lab: u8| {
            if min_agree == 0 {
                return true;
            }
            let (w, h) = (l.width as i64, l.height as i64);
            let (x, y) = (g as i64 % w, g as i64 / w);
            let mut same = 0;
            for (dx, dy) in [
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && v >= 0 && u < w && v < h && l.labels[(v * w + u) as usize] == lab {
                    same += 1;
                }
            }
            same >= min_agree
        };
        let mut count = [0usize; 256];
        for (g, &lab) in l.labels.iter().enumerate() {
            if lab >= armpose_robot::label::FIRST_PART && depth_at(g).2 > 0 && agrees(g, lab) {
                count[lab as usize] += 1;
            }
        }
        let present = count.iter().filter(|&&c| c > 0).count().max(1);
        let share = (self.params.max_points / present).max(1);
        let mut every = [0usize; 256];
        for (e, &c) in every.iter_mut().zip(&count) {
            *e = c.div_ceil(share).max(1);
        }
        let points = &mut self.buf.points;
        points.clear();
        let mut seen = [0usize; 256];
        for (g, &lab) in l.labels.iter().enumerate() {
            if lab < armpose_robot::label::FIRST_PART {
                continue;
            }
            let (x, y, mm) = depth_at(g);
            if mm == 0 || !agrees(g, lab) {
                continue;
            }
            seen[lab as usize] += 1;
            if seen[lab as usize] % every[lab as usize] != 0 {
                continue;
            }
            let z = mm as f64 * 1e-3;
            points.push((
                Vector3::new(
                    (x as f64 - d.camera.cx) * z / d.camera.fx,
                    (y as f64 - d.camera.cy) * z / d.camera.fy,
                    z,
                ),
                lab,
            ));
        }
    }

    /// Adds the depth pixels around where the static links are seen from `camera` (labelled
    /// [`armpose_robot::label::ROBOT_STATIC`], whatever the classifier said), evenly up to
    /// `static_points`: they place an external camera against the base.
    fn collect_static_points(
        &mut self,
        robot: &Robot,
        frame: &FitFrame<'_>,
        start: &JointConfig,
        camera: &Isometry3<f64>,
    ) -> Result<(), FitError> {
        let budget = self.params.static_points;
        if budget == 0 {
            return Ok(());
        }
        robot.forward_into(start, &mut self.buf.fwd)?;
        let (d, l) = (&frame.depth, &frame.labels);
        let cam_inv = camera.inverse();
        // The static links' bounding circles on the label grid, and the height of their lowest
        // point: what lies below it is what the robot stands on (a floor or a table top, which
        // would pull the base onto it), not the robot.
        let mut boxes: Vec<(i64, i64, i64, i64)> = Vec::new();
        let mut floor_z = f64::INFINITY;
        let margin = self.params.grid.margin_m;
        for &link in &self.grid_links {
            if !self.static_links[link] {
                continue;
            }
            let (lo, hi) = self.grids[link].as_ref().expect("grid link").bounds();
            let (lo, hi) = (lo.add_scalar(margin), hi.add_scalar(-margin));
            for k in 0..8 {
                let corner = Point3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                floor_z = floor_z.min((self.buf.fwd.links[link] * corner).z);
            }
            let (c, r2) = self.spheres[link];
            let y = cam_inv * (self.buf.fwd.links[link] * c);
            let r = r2.sqrt() + self.params.outlier_m;
            if y.z <= r.max(0.05) {
                continue;
            }
            let s = l.stride as f64;
            let (u, v) = (
                (d.camera.fx * y.x / y.z + d.camera.cx) / s,
                (d.camera.fy * y.y / y.z + d.camera.cy) / s,
            );
            let rad = r * d.camera.fx.max(d.camera.fy) / (y.z - r) / s;
            boxes.push((
                (u - rad).floor().max(0.0) as i64,
                (v - rad).floor().max(0.0) as i64,
                ((u + rad).ceil() as i64).min(l.width as i64 - 1),
                ((v + rad).ceil() as i64).min(l.height as i64 - 1),
            ));
        }
        let inside = |x: i64, y: i64| {
            boxes
                .iter()
                .any(|&(x0, y0, x1, y1)| x >= x0 && x <= x1 && y >= y0 && y <= y1)
        };
        let above_floor_z = floor_z + self.params.floor_clearance_m;
        let candidate = |g: usize| {
            let (x, y) = ((g as u32 % l.width) as i64, (g as u32 / l.width) as i64);
            let mm =
                d.depth_mm[(y as u32 * l.stride * d.camera.width + x as u32 * l.stride) as usize];
            if l.labels[g] >= armpose_robot::label::FIRST_PART || mm == 0 || !inside(x, y) {
                return None;
            }
            let z = mm as f64 * 1e-3;
            let (px, py) = ((x as u32 * l.stride) as f64, (y as u32 * l.stride) as f64);
            let p = Vector3::new(
                (px - d.camera.cx) * z / d.camera.fx,
                (py - d.camera.cy) * z / d.camera.fy,
                z,
            );
            ((camera * Point3::from(p)).z >= above_floor_z).then_some(p)
        };
        let count = (0..l.labels.len())
            .filter(|&g| candidate(g).is_some())
            .count();
        if count == 0 {
            return Ok(());
        }
        let every = count.div_ceil(budget).max(1);
        let mut seen = 0usize;
        for g in 0..l.labels.len() {
            let Some(p) = candidate(g) else {
                continue;
            };
            seen += 1;
            if !seen.is_multiple_of(every) {
                continue;
            }
            self.buf
                .points
                .push((p, armpose_robot::label::ROBOT_STATIC));
        }
        Ok(())
    }

    /// The chamfer distance (3-4 weights, in grid pixels) of every label-grid pixel to the
    /// nearest robot pixel.
    fn distance_transform(&mut self, l: &LabelGrid<'_>) {
        let (w, h) = (l.width as usize, l.height as usize);
        let dt = &mut self.buf.dt;
        dt.clear();
        let far = (w + h) as f32 * 3.0;
        dt.extend(l.labels.iter().map(|&lab| {
            if lab >= armpose_robot::label::FIRST_PART {
                0.0
            } else {
                far
            }
        }));
        let (a, b) = (1.0f32, 4.0 / 3.0);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let mut v = dt[i];
                if x > 0 {
                    v = v.min(dt[i - 1] + a);
                }
                if y > 0 {
                    v = v.min(dt[i - w] + a);
                    if x > 0 {
                        v = v.min(dt[i - w - 1] + b);
                    }
                    if x + 1 < w {
                        v = v.min(dt[i - w + 1] + b);
                    }
                }
                dt[i] = v;
            }
        }
        for y in (0..h).rev() {
            for x in (0..w).rev() {
                let i = y * w + x;
                let mut v = dt[i];
                if x + 1 < w {
                    v = v.min(dt[i + 1] + a);
                }
                if y + 1 < h {
                    v = v.min(dt[i + w] + a);
                    if x + 1 < w {
                        v = v.min(dt[i + w + 1] + b);
                    }
                    if x > 0 {
                        v = v.min(dt[i + w - 1] + b);
                    }
                }
                dt[i] = v;
            }
        }
    }

    /// Fills `row` (over the unknowns) with the derivative of `dir . x` for a point `p` (root
    /// frame) fixed on `link`, moving relative to the camera; `dir` in the root frame.
    fn jacobian_row(&mut self, link: LinkId, p: &Vector3<f64>, dir: &Vector3<f64>) {
        let row = &mut self.buf.row;
        for &u in &self.touched[link] {
            row[u] = 0.0;
        }
        for t in &self.chains[link] {
            let (axis, origin) = &self.buf.axes[t.joint];
            let v = if t.rotational {
                axis.cross(&(p - origin))
            } else {
                *axis
            };
            row[t.unknown] += t.coef * v.dot(dir);
        }
        // The camera's correction moves it on the right (in its own frame): a point fixed to the
        // link moves relative to it by -(w x (p - c) + v), rotated into the camera frame.
        if self.n_camera > 0 {
            let nj = self.unknowns.len();
            let rt = &self.buf.cam_rt;
            let dv = -(rt * dir);
            let dw = -(rt * (p - self.buf.cam_t).cross(dir));
            for k in 0..3 {
                row[nj + k] = dv[k];
                row[nj + 3 + k] = dw[k];
            }
        }
    }

    /// Adds `weight * row row^T` and `weight * row * r` over the link's unknowns.
    fn accumulate(&mut self, link: LinkId, weight: f64, r: f64) {
        let buf = &mut self.buf;
        for &a in &self.touched[link] {
            let ra = buf.row[a] * weight;
            buf.grad[a] += ra * r;
            for &b in &self.touched[link] {
                buf.hess_data[(a, b)] += ra * buf.row[b];
            }
        }
    }

    /// The link nearest to `x` (root frame), a link of the labelled part winning within the hint:
    /// the link, the signed distance and its gradient (link frame); `None` beyond `outlier_m`.
    fn associate(
        &self,
        x: &Vector3<f64>,
        label: u8,
        outlier_m: f64,
    ) -> Option<(LinkId, f64, Vector3<f64>)> {
        // The candidates by the nearest cell's distance, the labelled part's links first; a link
        // whose block bound cannot beat the best so far is passed over without a load.
        let mut best: Option<(LinkId, f64)> = None;
        let on_base = label == armpose_robot::label::ROBOT_STATIC;
        for pass in [true, false] {
            for &l in &self.grid_links {
                if (self.link_labels[l] == label) != pass || (on_base && !self.static_links[l]) {
                    continue;
                }
                if (x - self.buf.sphere_centre[l]).norm_squared() > self.spheres[l].1 {
                    continue;
                }
                let (rt, t) = &self.buf.link_inv[l];
                let grid = self.grids[l].as_ref().expect("grid link");
                let xl = rt * x + t;
                let hint = if pass { 0.0 } else { self.params.label_hint_m };
                let Some(bound) = grid.lower_bound(&xl) else {
                    continue;
                };
                if best.is_some_and(|(_, bh)| bound + hint >= bh) {
                    continue;
                }
                if let Some(d) = grid.nearest(&xl)
                    && best.is_none_or(|(_, bh)| d + hint < bh)
                {
                    best = Some((l, d + hint));
                }
            }
        }
        let (l, _) = best?;
        let (rt, t) = &self.buf.link_inv[l];
        let grid = self.grids[l].as_ref().expect("grid link");
        grid.sample(&(rt * x + t))
            .filter(|(d, _)| d.abs() <= outlier_m)
            .map(|(d, g)| (l, d, g))
    }

    /// Evaluates the cost at `q` with the curvature and gradient of every term; with `associate`
    /// each point finds its link afresh, otherwise it keeps the last one.
    #[expect(
        clippy::too_many_arguments,
        reason = "one evaluation's point (joints, camera), its inputs and its settings; the solver's state is self"
    )]
    fn evaluate(
        &mut self,
        robot: &Robot,
        frame: &FitFrame<'_>,
        q: &JointConfig,
        camera: &[f64; CAMERA_PARAMETERS],
        prior: &Prior<'_>,
        recorded_camera: Option<&Isometry3<f64>>,
        scale: f64,
        associate: bool,
    ) -> Result<Evaluation, FitError> {
        robot.forward_into(q, &mut self.buf.fwd)?;
        let cam = match (self.camera_link, recorded_camera) {
            (Some(c), _) => self.buf.fwd.links[c],
            (None, Some(p)) => corrected_camera(p, camera),
            (None, None) => unreachable!("checked by fit_into"),
        };
        let cam_inv = cam.inverse();
        self.buf.cam_rt = cam.rotation.to_rotation_matrix().into_inner().transpose();
        self.buf.cam_t = cam.translation.vector;
        for &l in &self.grid_links {
            let pose = &self.buf.fwd.links[l];
            let rt = pose.rotation.to_rotation_matrix().into_inner().transpose();
            self.buf.link_inv[l] = (rt, -(rt * pose.translation.vector));
            self.buf.sphere_centre[l] = (pose * self.spheres[l].0).coords;
        }
        for chain in &self.chains {
            for t in chain {
                let frame = &self.buf.fwd.joint_frames[t.joint];
                self.buf.axes[t.joint] = (
                    frame.rotation * robot.joints[t.joint].axis.into_inner(),
                    frame.translation.vector,
                );
            }
        }
        self.buf.hess_data.fill(0.0);
        self.buf.grad.fill(0.0);
        let p = self.params;
        let mut e = Evaluation::default();
        let (delta, outlier_m) = (p.huber_m * scale, p.outlier_m * scale);
        let huber = |r: f64| {
            let a = r.abs();
            if a <= delta {
                (r * r, 1.0)
            } else {
                (2.0 * delta * a - delta * delta, delta / a)
            }
        };
        let inv_s2 = 1.0 / (p.point_sigma_m * p.point_sigma_m);

        // Observed points against the nearest link's surface.
        let n_points = self.buf.points.len();
        let w_point = p.effective_points / n_points.max(1) as f64 * inv_s2;
        let outlier_cost = 0.5 * w_point * huber(outlier_m).0;
        for i in 0..n_points {
            let (x_cam, label) = self.buf.points[i];
            let x_root = cam * Point3::from(x_cam);
            let found = if associate {
                let found = self.associate(&x_root.coords, label, outlier_m);
                self.buf.assoc[i] = found.map(|(l, _, _)| l);
                found
            } else {
                self.buf.assoc[i].and_then(|l| {
                    let (rt, t) = &self.buf.link_inv[l];
                    let grid = self.grids[l].as_ref().expect("grid link");
                    grid.sample(&(rt * x_root.coords + t))
                        .filter(|(d, _)| d.abs() <= outlier_m)
                        .map(|(d, g)| (l, d, g))
                })
            };
            let Some((link, d, g)) = found else {
                e.cost += outlier_cost;
                continue;
            };
            let gn = g.norm();
            if gn < 1e-6 {
                e.cost += outlier_cost;
                continue;
            }
            let (rho, w) = huber(d);
            e.cost += 0.5 * w_point * rho;
            if d.abs() <= 2.0 * p.huber_m {
                e.inliers += 1;
                e.inlier_sq += d * d;
            }
            // The interpolant's own gradient (not normalised): the derivative of this residual.
            let normal = self.buf.fwd.links[link].rotation * g;
            // d(sdf)/d(theta) = -n . v(x): the surface moving towards the point shrinks it.
            self.jacobian_row(link, &x_root.coords, &(-normal));
            self.accumulate(link, w_point * w, d);
        }

        // Free space: model surface facing the camera where the image saw past it.
        if p.free_space_weight > 0.0 && !self.samples.is_empty() {
            let d = &frame.depth;
            let l = &frame.labels;
            let w_free =
                p.free_space_weight * p.effective_points / self.samples.len() as f64 * inv_s2;
            let (gw, gh) = (l.width as i64, l.height as i64);
            for s in 0..self.samples.len() {
                let sample = self.samples[s];
                // The labels do not show a static link (the classifier takes it for background):
                // its silhouette cannot be told from free space (for an external camera, its
                // pixels are observed points instead).
                if self.static_links[sample.link] {
                    continue;
                }
                let link_pose = self.buf.fwd.links[sample.link];
                let x_root = link_pose * sample.point;
                let y = cam_inv * x_root;
                if y.z < 0.05 {
                    continue;
                }
                let n_cam = cam_inv.rotation * (link_pose.rotation * sample.normal);
                if n_cam.dot(&y.coords) >= 0.0 {
                    continue;
                }
                let u = d.camera.fx * y.x / y.z + d.camera.cx;
                let v = d.camera.fy * y.y / y.z + d.camera.cy;
                let (gx, gy) = (
                    (u / l.stride as f64).round() as i64,
                    (v / l.stride as f64).round() as i64,
                );
                if gx < 1 || gy < 1 || gx >= gw - 1 || gy >= gh - 1 {
                    continue;
                }
                let (px, py) = (gx as u32 * l.stride, gy as u32 * l.stride);
                let mm = d.depth_mm[(py * d.camera.width + px) as usize];
                // No return: nothing within range, or a projector shadow (which lies beside the
                // robot, where the distance to its pixels is small anyway).
                let z_obs = if mm == 0 {
                    f64::INFINITY
                } else {
                    mm as f64 * 1e-3
                };
                if z_obs < y.z + p.depth_tolerance_m {
                    // Hidden behind a nearer surface, or on it.
                    continue;
                }
                let gi = (gy * gw + gx) as usize;
                let dist_px = self.buf.dt[gi] as f64;
                if dist_px <= 0.0 {
                    continue;
                }
                let gu = 0.5 * (self.buf.dt[gi + 1] - self.buf.dt[gi - 1]) as f64;
                let gv =
                    0.5 * (self.buf.dt[gi + gw as usize] - self.buf.dt[gi - gw as usize]) as f64;
                let f = 0.5 * (d.camera.fx + d.camera.fy);
                let r = dist_px * l.stride as f64 * y.z / f;
                e.free_space_hits += 1;
                let (rho, w) = huber(r);
                e.cost += 0.5 * w_free * rho;
                let dir_cam = Vector3::new(gu, gv, -(gu * y.x + gv * y.y) / y.z);
                let dir_root = cam.rotation * dir_cam;
                self.jacobian_row(sample.link, &x_root.coords, &dir_root);
                self.accumulate(sample.link, w_free * w, r);
            }
        }

        // The joint estimates, weakly.
        let s2 = p.estimate_robust_m * p.estimate_robust_m;
        let inv_e2 = 1.0 / (p.estimate_sigma_m * p.estimate_sigma_m);
        let (_, mean_conf) = JointObservation::mean_confidence(frame.estimates);
        for (k, est) in frame.estimates.iter().enumerate() {
            let Some(o) = est.filter(JointObservation::is_usable) else {
                continue;
            };
            let j = robot.parts.estimated[k];
            let link = robot.joints[j].parent;
            let x_root = self.buf.fwd.joint_frames[j].translation.vector;
            let y = cam_inv * Point3::from(x_root);
            let r = y.coords - Vector3::new(o.position[0], o.position[1], o.position[2]);
            let c = o.confidence / mean_conf;
            let r2 = r.norm_squared();
            e.cost += 0.5 * c * s2 * (r2 / s2).ln_1p() * inv_e2;
            let w = c / (1.0 + r2 / s2) * inv_e2;
            for a in 0..3 {
                let dir_root = cam.rotation * Vector3::ith(a, 1.0);
                self.jacobian_row(link, &x_root, &dir_root);
                self.accumulate(link, w, r[a]);
            }
        }

        // The prior, over the joints and (when it is fitted) the camera.
        let n_act = self.n_actuated;
        let nj = self.unknowns.len();
        let free = self.buf.free_camera;
        let buf = &mut self.buf;
        if self.n_camera > 0 && !free {
            // The recorded camera pose is taken as exact: its unknowns stay where they are.
            for a in nj..nj + self.n_camera {
                buf.grad[a] = 0.0;
                for b in 0..nj + self.n_camera {
                    buf.hess_data[(a, b)] = 0.0;
                    buf.hess_data[(b, a)] = 0.0;
                }
            }
        }
        buf.hess.copy_from(&buf.hess_data);
        // Solver index -> parameter index, and the parameter's value.
        let unknowns = &self.unknowns;
        let param = |u: usize| -> Option<(usize, f64)> {
            if u < nj {
                Some((unknowns[u], q.0[unknowns[u]]))
            } else if free {
                Some((n_act + u - nj, camera[u - nj]))
            } else {
                None
            }
        };
        let n = nj + self.n_camera;
        for u in 0..n {
            let Some((i, qi)) = param(u) else {
                buf.hess[(u, u)] = 1.0;
                continue;
            };
            let dqi = qi - prior.centre[i];
            match prior.information {
                None => {
                    let inv = 1.0 / (prior.sigma[i] * prior.sigma[i]);
                    e.cost += 0.5 * dqi * dqi * inv;
                    buf.hess[(u, u)] += inv;
                    buf.grad[u] += dqi * inv;
                }
                Some(info) => {
                    for v in 0..n {
                        let Some((k, qk)) = param(v) else {
                            continue;
                        };
                        let dqk = qk - prior.centre[k];
                        e.cost += 0.5 * dqi * info[(i, k)] * dqk;
                        buf.hess[(u, v)] += info[(i, k)];
                        buf.grad[u] += info[(i, k)] * dqk;
                    }
                }
            }
        }
        Ok(e)
    }

    /// The damped step `(H + lambda diag(H))^-1 g` into `buf.step` (to be subtracted).
    fn solve_step(&mut self, lambda: f64) {
        let buf = &mut self.buf;
        buf.system.copy_from(&buf.hess);
        for u in 0..buf.system.nrows() {
            buf.system[(u, u)] *= 1.0 + lambda;
        }
        buf.step.copy_from(&buf.grad);
        let system = std::mem::replace(&mut buf.system, DMatrix::zeros(0, 0));
        match nalgebra::Cholesky::new(system) {
            Some(chol) => {
                chol.solve_mut(&mut buf.step);
                buf.system = chol.unpack_dirty();
            }
            None => {
                let n = buf.step.len();
                buf.step.fill(0.0);
                buf.system = DMatrix::zeros(n, n);
            }
        }
    }

    /// Per parameter, the marginal standard deviation from the image terms alone.
    fn data_sigmas(&mut self, out: &mut [f64], free_camera: bool) {
        let buf = &mut self.buf;
        let nj = self.unknowns.len();
        let n = nj + self.n_camera;
        if n == 0 {
            return;
        }
        let max_diag = (0..n).map(|k| buf.hess_data[(k, k)]).fold(0.0, f64::max);
        if max_diag <= 0.0 {
            return;
        }
        // A ridge far below any informed direction: unseen joints get a huge variance.
        let ridge = 1e-9 * max_diag;
        buf.system.copy_from(&buf.hess_data);
        for u in 0..n {
            buf.system[(u, u)] += ridge;
        }
        let system = std::mem::replace(&mut buf.system, DMatrix::zeros(0, 0));
        let Some(chol) = nalgebra::Cholesky::new(system) else {
            buf.system = DMatrix::zeros(n, n);
            return;
        };
        for u in 0..n {
            let i = if u < nj {
                self.unknowns[u]
            } else if free_camera {
                self.n_actuated + u - nj
            } else {
                continue;
            };
            buf.unit.fill(0.0);
            buf.unit[u] = 1.0;
            chol.solve_mut(&mut buf.unit);
            let var = buf.unit[u];
            // Beyond a radian the image says nothing about the joint.
            out[i] = if var.is_finite() && var < 1.0 {
                var.sqrt()
            } else {
                f64::INFINITY
            };
        }
        buf.system = chol.unpack_dirty();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use armpose_render::{DepthCamera, Intrinsics, RenderScene, SensorModel};

    fn dual_wam() -> Robot {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/dual_wam");
        Robot::load(&dir).unwrap()
    }

    /// An ideal render of `robot` at `q` from `cam`, with its label grid at stride 2.
    struct Rendered {
        intr: Intrinsics,
        depth: Vec<u16>,
        labels: Vec<u8>,
        grid: (u32, u32, u32),
    }

    impl Rendered {
        fn new(robot: &Robot, q: &JointConfig, cam: &Isometry3<f64>) -> Rendered {
            let intr = Intrinsics::xtion();
            let scene = RenderScene::robot(robot);
            let fk = robot.forward(q).unwrap();
            let img = DepthCamera::new(intr, SensorModel::ideal()).capture(
                &scene,
                &scene.world_poses(&fk),
                cam,
                1,
                0,
            );
            let stride = 2u32;
            let (gw, gh) = (intr.width / stride, intr.height / stride);
            let labels = (0..gh)
                .flat_map(|y| (0..gw).map(move |x| (x, y)))
                .map(|(x, y)| img.labels[((y * stride) * intr.width + x * stride) as usize])
                .collect();
            Rendered {
                intr,
                depth: img.depth_mm(),
                labels,
                grid: (gw, gh, stride),
            }
        }

        fn frame<'a>(
            &'a self,
            estimates: &'a [Option<JointObservation>],
            camera_pose: Option<&'a Isometry3<f64>>,
        ) -> FitFrame<'a> {
            let (intr, (width, height, stride)) = (&self.intr, self.grid);
            FitFrame {
                depth: DepthImage {
                    camera: *intr,
                    depth_mm: &self.depth,
                },
                labels: LabelGrid {
                    width,
                    height,
                    stride,
                    labels: &self.labels,
                },
                estimates,
                camera_pose,
            }
        }
    }

    /// The analytic gradient of the cost equals its finite differences.
    #[test]
    fn the_gradient_matches_finite_differences() {
        let robot = dual_wam();
        // Both hands in view (a frame of the synthetic trajectory).
        let angles = [
            ("left_j2", 85.0),
            ("left_j3", 31.0),
            ("left_j4", 19.0),
            ("left_j5", -5.0),
            ("left_j6", 65.0),
            ("left_j7", 58.0),
            ("left_f1_spread", 80.0),
            ("left_f1_prox", 60.0),
            ("right_j1", -42.0),
            ("right_j2", 39.0),
            ("right_j3", -57.0),
            ("right_j4", 85.0),
            ("right_j5", -13.0),
            ("right_j6", -42.0),
            ("right_j7", 94.0),
            ("right_f2_prox", 120.0),
            ("head_pan", -10.0),
            ("head_tilt", 40.0),
        ];
        let mut q = JointConfig::zeros(&robot);
        for (name, deg) in angles {
            q.0[robot.actuated_index[robot.joint(name).unwrap()].unwrap()] = f64::to_radians(deg);
        }
        let fk = robot.forward(&q).unwrap();
        let cam = fk.links[robot.camera_link.unwrap()];
        let r = Rendered::new(&robot, &q, &cam);
        let est = vec![None; robot.parts.estimated.len()];
        let frame = r.frame(&est, None);
        let mut fit = DenseFit::new(
            &robot,
            DenseParams {
                free_space_weight: 0.0,
                ..DenseParams::default()
            },
        )
        .unwrap();
        fit.collect_points(&frame);
        fit.buf.assoc.resize(fit.buf.points.len(), None);
        fit.distance_transform(&frame.labels);
        let sigma = vec![0.1; q.0.len()];
        let mut off = q.clone();
        for v in off.0.iter_mut() {
            *v += 0.01;
        }
        let prior = Prior {
            centre: &q.0,
            sigma: &sigma,
            information: None,
        };
        let e0 = fit
            .evaluate(
                &robot,
                &frame,
                &off,
                &[0.0; CAMERA_PARAMETERS],
                &prior,
                None,
                1.0,
                true,
            )
            .unwrap();
        let grad = fit.buf.grad.clone();
        let at_truth = fit
            .evaluate(
                &robot,
                &frame,
                &q,
                &[0.0; CAMERA_PARAMETERS],
                &prior,
                None,
                1.0,
                true,
            )
            .unwrap();
        eprintln!(
            "cost at the offset {:.4}, at the truth {:.4}, inliers {}/{}",
            e0.cost,
            at_truth.cost,
            at_truth.inliers,
            fit.buf.points.len()
        );
        for (u, &i) in fit.unknowns.clone().iter().enumerate() {
            let h = 1e-6;
            let mut a = off.clone();
            a.0[i] += h;
            let ca = fit
                .evaluate(
                    &robot,
                    &frame,
                    &a,
                    &[0.0; CAMERA_PARAMETERS],
                    &prior,
                    None,
                    1.0,
                    true,
                )
                .unwrap()
                .cost;
            a.0[i] -= 2.0 * h;
            let cb = fit
                .evaluate(
                    &robot,
                    &frame,
                    &a,
                    &[0.0; CAMERA_PARAMETERS],
                    &prior,
                    None,
                    1.0,
                    true,
                )
                .unwrap()
                .cost;
            let num = (ca - cb) / (2.0 * h);
            let name = &robot.joints[robot.actuated[i]].name;
            eprintln!("{name}: analytic {:.5} numeric {:.5}", grad[u], num);
            assert!(
                (grad[u] - num).abs() <= 1e-3 * num.abs().max(1.0),
                "{name}: {} vs {num}",
                grad[u]
            );
        }
    }

    /// With an external camera fitted, the analytic gradient in the camera's corrections equals
    /// its finite differences too.
    #[test]
    fn the_camera_gradient_matches_finite_differences() {
        let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/robots/franka_panda/panda.urdf");
        let robot = Robot::load(&urdf).unwrap();
        let mut q = JointConfig::mid_range(&robot);
        q.0[1] = 0.4;
        q.0[3] = -1.9;
        q.0[5] = 2.0;
        let cam = armpose_robot::spatial::look_at(
            Point3::new(1.3, -0.5, 0.9),
            Point3::new(0.1, 0.0, 0.35),
            Vector3::z(),
        );
        let r = Rendered::new(&robot, &q, &cam);
        let est: Vec<Option<JointObservation>> = positions(&robot, &q, &cam);
        let recorded = cam
            * Isometry3::from_parts(
                Vector3::new(0.004, -0.003, 0.002).into(),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.004, 0.006, -0.003)),
            );
        let frame = r.frame(&est, Some(&recorded));
        // Without the free-space term, as above: its Gauss-Newton direction leaves out how the
        // residual's metres-per-pixel change with depth.
        let mut fit = DenseFit::new(
            &robot,
            DenseParams {
                free_space_weight: 0.0,
                ..DenseParams::default()
            },
        )
        .unwrap();
        fit.buf.free_camera = true;
        fit.collect_points(&frame);
        let before = fit.buf.points.len();
        fit.collect_static_points(&robot, &frame, &q, &recorded)
            .unwrap();
        assert!(fit.buf.points.len() > before + 50, "no base points");
        fit.buf.assoc.resize(fit.buf.points.len(), None);
        fit.distance_transform(&frame.labels);
        let n_act = robot.actuated.len();
        let mut centre = q.0.clone();
        centre.extend([0.0; CAMERA_PARAMETERS]);
        let sigma = vec![0.1; centre.len()];
        let prior = Prior {
            centre: &centre,
            sigma: &sigma,
            information: None,
        };
        let c0 = [0.001, 0.002, -0.001, 0.001, -0.002, 0.0015];
        let nj = fit.unknowns.len();
        fit.evaluate(&robot, &frame, &q, &c0, &prior, Some(&recorded), 1.0, true)
            .unwrap();
        let grad = fit.buf.grad.clone();
        // Finite differences of the right perturbation recorded * exp(c0) * exp(h e_k), at the
        // points' association of c0 (kept, so that the cost is smooth).
        let base = corrected_camera(&recorded, &c0);
        for k in 0..CAMERA_PARAMETERS {
            let h = 1e-6;
            let mut cost = [0.0; 2];
            for (s, sign) in [1.0, -1.0].into_iter().enumerate() {
                let mut e = [0.0; CAMERA_PARAMETERS];
                e[k] = sign * h;
                let moved = corrected_camera(&base, &e);
                cost[s] = fit
                    .evaluate(
                        &robot,
                        &frame,
                        &q,
                        &[0.0; CAMERA_PARAMETERS],
                        &prior,
                        Some(&moved),
                        1.0,
                        false,
                    )
                    .unwrap()
                    .cost;
            }
            // The prior's part is not the same: it sees c = 0 above; take it out of both.
            let num = (cost[0] - cost[1]) / (2.0 * h);
            let prior_part = c0[k] / (0.1 * 0.1);
            let analytic = grad[nj + k] - prior_part;
            eprintln!("camera {k}: analytic {analytic:.4} numeric {num:.4}");
            assert!(
                (analytic - num).abs() <= 2e-3 * num.abs().max(1.0),
                "camera parameter {k}: {analytic} vs {num}"
            );
        }
        assert_eq!(n_act + CAMERA_PARAMETERS, centre.len());
    }

    /// The true joint positions in the camera frame, as joint estimates.
    fn positions(
        robot: &Robot,
        q: &JointConfig,
        cam: &Isometry3<f64>,
    ) -> Vec<Option<JointObservation>> {
        armpose_robot::joint_positions_in_camera(robot, q, Some(cam))
            .unwrap()
            .into_iter()
            .map(|p| {
                Some(JointObservation {
                    position: p,
                    confidence: 1.0,
                })
            })
            .collect()
    }
}
