//! Kinematic optimisation (the paper's step 6): the joint configuration that best explains the
//! joint positions estimated from the image, starting from the joint encoders.
//!
//! Model: estimated joint `j` (in [`PartTable::estimated`](crate::PartTable) order) sits at
//! `p_j(theta) = T_cam^-1 * joint_point_j(theta)` in the camera frame. When the robot carries its
//! camera (`Robot::camera_link`), `T_cam = T_cam(theta)` and the joints moving the camera (a head's
//! pan and tilt) are unknowns like the others; otherwise the caller gives `T_cam`, the camera pose in
//! the robot base frame.
//!
//! Cost, minimised by damped Gauss-Newton (Levenberg-Marquardt) with iteratively re-weighted
//! residuals:
//!
//! ```text
//! F(theta) = 1/2 sum_j c_j rho(|p_hat_j - p_j(theta)|) / sigma_p^2
//!          + 1/2 sum_i (theta_i - theta0_i)^2 / sigma_prior^2
//! rho(r)   = s^2 ln(1 + r^2 / s^2)          (Cauchy, s = robust_scale_m)
//! ```
//!
//! `c_j` is the estimate's confidence divided by the mean confidence of the present estimates.
//! `sigma_p` ([`CorrectParams::position_sigma_m`]) is the expected error of a correctly classified
//! estimate; it gives the position term its scale against the angle prior (metres against radians).
//! The Cauchy loss weighs a residual `r` by `1 / (1 + r^2 / s^2)`: a misclassified joint half a
//! metre away pulls a hundred times less than a correct one. Each step solves
//! `(J^T W J + I / sigma_prior^2 + lambda I) dtheta = J^T W r - (theta - theta0) / sigma_prior^2`,
//! is clamped to the joint limits (continuous joints are unbounded), and is taken only when it
//! lowers `F`; otherwise `lambda` grows tenfold and the step is retried.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3xX, Point3, Vector3};

use crate::error::RobotError;
use crate::kinematics::{Forward, JointConfig};
use crate::model::{JointId, LinkId, Robot};

/// A step whose largest joint change is below this (radians or metres) ends the optimisation.
const STEP_TOLERANCE: f64 = 1e-5;
/// Damping beyond this (relative to the largest curvature) means no step can lower the cost.
const MAX_RELATIVE_DAMPING: f64 = 1e10;
/// A joint this close to a limit counts as resting on it.
const LIMIT_EPS: f64 = 1e-12;

/// Settings of the kinematic correction.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrectParams {
    /// Most linear solves (accepted or rejected steps) per correction.
    pub max_iterations: u32,
    /// Standard deviation of the encoder prior (radians, metres for prismatic joints): with 0.1,
    /// encoder errors of a few degrees are cheap.
    pub prior_sigma_rad: f64,
    /// Scale of the Cauchy loss on an estimate's residual distance (metres): residuals well
    /// beyond it (misclassified joints) lose their pull.
    pub robust_scale_m: f64,
    /// Expected error of a correctly classified joint estimate (metres): the position term's
    /// scale against the angle prior.
    pub position_sigma_m: f64,
    /// With fewer present estimates the encoders are returned unchanged
    /// ([`CorrectStatus::NotEnoughEstimates`]).
    pub min_estimates: usize,
}

impl Default for CorrectParams {
    fn default() -> Self {
        CorrectParams {
            max_iterations: 30,
            prior_sigma_rad: 0.1,
            robust_scale_m: 0.05,
            // For a forest without a scale of its own (`armpose tune-votes` fits one to each
            // forest, and the forest's wins): between what fitted forests chose, 0.005 m for the
            // shipped one and 0.08 m for the Panda's weaker one (models/README.md).
            position_sigma_m: 0.015,
            min_estimates: 3,
        }
    }
}

/// How a correction ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CorrectStatus {
    /// The last step was below the tolerance, or no step could lower the cost further.
    Converged,
    /// `max_iterations` ran out first; the configuration is the best one found.
    MaxIterations,
    /// Fewer than `min_estimates` usable estimates: the encoder reading is returned unchanged.
    NotEnoughEstimates,
}

/// The result of one correction.
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    /// The corrected configuration (actuated order), within the joint limits.
    pub config: JointConfig,
    /// Linear solves done (accepted and rejected steps).
    pub iterations: u32,
    /// Confidence-weighted RMS distance (metres) between the used estimates and the corrected
    /// joint positions; 0 when no estimate was used.
    pub residual_m: f64,
    /// The same at the encoder reading.
    pub initial_residual_m: f64,
    /// Number of estimates used (present, finite, positive confidence).
    pub used: usize,
    /// How the correction ended.
    pub status: CorrectStatus,
}

impl Default for Correction {
    /// An empty correction (no configuration, nothing used), to be filled by
    /// [`Corrector::correct_into`].
    fn default() -> Self {
        Correction {
            config: JointConfig(Vec::new()),
            iterations: 0,
            residual_m: 0.0,
            initial_residual_m: 0.0,
            used: 0,
            status: CorrectStatus::NotEnoughEstimates,
        }
    }
}

/// One estimated joint position, in the camera frame (optical: x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointObservation {
    /// The estimated joint-axis point, in metres in the camera frame.
    pub position: [f64; 3],
    /// Its confidence (> 0); only ratios between estimates matter.
    pub confidence: f64,
}

impl JointObservation {
    /// True for an estimate a correction can use: finite, with a positive confidence.
    pub fn is_usable(&self) -> bool {
        self.position.iter().all(|v| v.is_finite())
            && self.confidence.is_finite()
            && self.confidence > 0.0
    }

    /// The usable estimates' count and mean confidence (1 when there is none): confidences are
    /// weighed relative to it.
    pub fn mean_confidence(estimates: &[Option<JointObservation>]) -> (usize, f64) {
        let (used, sum) = estimates
            .iter()
            .flatten()
            .filter(|o| o.is_usable())
            .fold((0usize, 0.0), |(n, s), o| (n + 1, s + o.confidence));
        (used, if used > 0 { sum / used as f64 } else { 1.0 })
    }
}

/// Where the camera is: carried by the robot, or fixed in its base frame.
#[derive(Clone, Copy)]
enum Camera {
    OnRobot(LinkId),
    Fixed(Isometry3<f64>),
}

impl Camera {
    fn resolve(robot: &Robot, camera_pose: Option<&Isometry3<f64>>) -> Result<Camera, RobotError> {
        match (robot.camera_link, camera_pose) {
            (Some(link), _) => Ok(Camera::OnRobot(link)),
            (None, Some(pose)) => {
                let finite = pose.translation.vector.iter().all(|v| v.is_finite())
                    && pose.rotation.coords.iter().all(|v| v.is_finite());
                if !finite {
                    return Err(RobotError::NonFiniteInput {
                        robot: robot.name.clone(),
                        what: "the camera pose".to_string(),
                    });
                }
                Ok(Camera::Fixed(*pose))
            }
            (None, None) => Err(RobotError::NoCameraPose {
                robot: robot.name.clone(),
            }),
        }
    }

    /// The camera pose in the root frame for this forward kinematics.
    fn pose(&self, fwd: &Forward) -> Isometry3<f64> {
        match self {
            Camera::OnRobot(link) => fwd.links[*link],
            Camera::Fixed(pose) => *pose,
        }
    }
}

/// The estimated joints' positions in the camera frame (in `robot.parts.estimated` order) for
/// configuration `q`, for example to publish a corrected pose. `camera_pose` (the camera in the
/// robot base frame) is needed only when the robot carries no camera link, and ignored otherwise.
pub fn joint_positions_in_camera(
    robot: &Robot,
    q: &JointConfig,
    camera_pose: Option<&Isometry3<f64>>,
) -> Result<Vec<[f64; 3]>, RobotError> {
    let mut fk = Forward::default();
    let mut out = Vec::with_capacity(robot.parts.estimated.len());
    joint_positions_in_camera_into(robot, q, camera_pose, &mut fk, &mut out)?;
    Ok(out)
}

/// [`joint_positions_in_camera`] into `out` (cleared first), with `fk` as the forward-kinematics
/// buffer: once both have been used for this robot, no allocation. On error `out` is unchanged.
pub fn joint_positions_in_camera_into(
    robot: &Robot,
    q: &JointConfig,
    camera_pose: Option<&Isometry3<f64>>,
    fk: &mut Forward,
    out: &mut Vec<[f64; 3]>,
) -> Result<(), RobotError> {
    let camera = Camera::resolve(robot, camera_pose)?;
    robot.forward_into(q, fk)?;
    let cam_inv = camera.pose(fk).inverse();
    out.clear();
    out.extend(robot.parts.estimated.iter().map(|&j| {
        let p = cam_inv * fk.joint_point(j);
        [p.x, p.y, p.z]
    }));
    Ok(())
}

/// The kinematic correction of one robot, built once and reused for every frame: it holds the
/// set of adjusted joints and preallocated matrices.
#[derive(Debug, Clone)]
pub struct Corrector {
    robot_name: String,
    n_actuated: usize,
    camera_link: Option<LinkId>,
    setup: Setup,
    buf: Buffers,
    /// The current configuration.
    theta: JointConfig,
    /// The configuration a step leads to.
    trial: JointConfig,
}

/// What stays fixed during one correction.
#[derive(Debug, Clone)]
struct Setup {
    params: CorrectParams,
    estimated: Vec<JointId>,
    /// The adjusted joints, as indices into `Robot::actuated`.
    unknowns: Vec<usize>,
    /// Per unknown, its limits; `None` for continuous joints.
    limits: Vec<Option<(f64, f64)>>,
    /// Per estimate: position in the camera frame and normalised confidence, if usable.
    obs: Vec<Option<(Vector3<f64>, f64)>>,
}

/// Preallocated work space.
#[derive(Debug, Clone)]
struct Buffers {
    /// Per estimate, the row weight `c_j w_robust / sigma_p^2` at the last evaluation.
    row_weight: Vec<f64>,
    /// Jacobian of the camera-frame joint points (3 rows per estimate) in the unknowns.
    jac: DMatrix<f64>,
    /// `jac` with its rows weighted.
    wjac: DMatrix<f64>,
    /// Residuals `p_hat - p` (3 per estimate; zero for unused ones).
    resid: DVector<f64>,
    /// Gauss-Newton curvature with the prior, at the current configuration.
    hess: DMatrix<f64>,
    /// Negative gradient of the cost, at the current configuration.
    grad: DVector<f64>,
    /// The damped system, factorised in place.
    system: DMatrix<f64>,
    /// Right-hand side, then the step.
    step: DVector<f64>,
    /// Forward kinematics at the configuration last evaluated.
    fwd: Forward,
    /// One estimate's Jacobian in all actuated joints (3 x actuated).
    point_jac: Matrix3xX<f64>,
}

/// What an evaluation of the cost found.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    cost: f64,
    /// `sum c_j |r_j|^2`, for the RMS residual.
    weighted_sq: f64,
}

impl Corrector {
    /// A corrector for `robot` (it refuses other robots later). Fails when a parameter is out of range (non-positive or non-finite
    /// sigmas and scales).
    pub fn new(robot: &Robot, params: CorrectParams) -> Result<Corrector, RobotError> {
        for (name, v) in [
            ("prior_sigma_rad", params.prior_sigma_rad),
            ("robust_scale_m", params.robust_scale_m),
            ("position_sigma_m", params.position_sigma_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(RobotError::CorrectParams(format!(
                    "{name} must be positive and finite, got {v}"
                )));
            }
        }
        let estimated = robot.parts.estimated.clone();
        let mut chains: Vec<&[JointId]> = estimated
            .iter()
            .map(|&j| robot.ancestors[robot.joints[j].parent].as_slice())
            .collect();
        if let Some(cam) = robot.camera_link {
            chains.push(&robot.ancestors[cam]);
        }
        let unknowns: Vec<usize> = (0..robot.actuated.len())
            .filter(|&i| {
                let a = robot.actuated[i];
                chains.iter().any(|chain| {
                    chain
                        .iter()
                        .any(|&k| k == a || robot.joints[k].mimic.is_some_and(|m| m.target == a))
                })
            })
            .collect();
        let limits = unknowns.iter().map(|&i| robot.bounded_limits(i)).collect();
        let (m, n) = (estimated.len(), unknowns.len());
        Ok(Corrector {
            robot_name: robot.name.clone(),
            n_actuated: robot.actuated.len(),
            camera_link: robot.camera_link,
            setup: Setup {
                params,
                obs: vec![None; m],
                estimated,
                unknowns,
                limits,
            },
            buf: Buffers {
                row_weight: vec![0.0; m],
                jac: DMatrix::zeros(3 * m, n),
                wjac: DMatrix::zeros(3 * m, n),
                resid: DVector::zeros(3 * m),
                hess: DMatrix::zeros(n, n),
                grad: DVector::zeros(n),
                system: DMatrix::zeros(n, n),
                step: DVector::zeros(n),
                fwd: Forward::for_robot(robot),
                point_jac: Matrix3xX::zeros(robot.actuated.len()),
            },
            theta: JointConfig(vec![0.0; robot.actuated.len()]),
            trial: JointConfig(vec![0.0; robot.actuated.len()]),
        })
    }

    /// The settings this corrector uses.
    pub fn params(&self) -> &CorrectParams {
        &self.setup.params
    }

    /// The joints the correction adjusts, as indices into `Robot::actuated`: those that move an
    /// estimated joint point or the robot-carried camera. All others keep their encoder value.
    pub fn unknowns(&self) -> &[usize] {
        &self.setup.unknowns
    }

    /// Corrects the encoder reading `theta0` (actuated order) with the joint estimates
    /// (`robot.parts.estimated` order, camera frame; `None` for joints not found, and estimates
    /// with non-finite values or non-positive confidence are ignored). `camera_pose`, the camera in
    /// the robot base frame, is required when the robot carries no camera link and ignored when it
    /// does. Errors: wrong lengths, a non-finite `theta0` or camera pose, a missing camera pose, or
    /// a robot other than the one the corrector was built for.
    pub fn correct(
        &mut self,
        robot: &Robot,
        theta0: &JointConfig,
        estimates: &[Option<JointObservation>],
        camera_pose: Option<&Isometry3<f64>>,
    ) -> Result<Correction, RobotError> {
        let mut out = Correction {
            config: JointConfig(Vec::with_capacity(self.n_actuated)),
            ..Correction::default()
        };
        self.correct_into(robot, theta0, estimates, camera_pose, &mut out)?;
        Ok(out)
    }

    /// [`Corrector::correct`] into `out`, reusing `out.config`'s vector: after the first call
    /// (which sizes it) a correction does not allocate. On error `out` is left unchanged.
    pub fn correct_into(
        &mut self,
        robot: &Robot,
        theta0: &JointConfig,
        estimates: &[Option<JointObservation>],
        camera_pose: Option<&Isometry3<f64>>,
        out: &mut Correction,
    ) -> Result<(), RobotError> {
        let setup = &mut self.setup;
        if robot.name != self.robot_name
            || robot.actuated.len() != self.n_actuated
            || robot.camera_link != self.camera_link
            || robot.parts.estimated != setup.estimated
        {
            return Err(RobotError::CorrectorRobot {
                built_for: self.robot_name.clone(),
                got: robot.name.clone(),
            });
        }
        if theta0.0.len() != self.n_actuated {
            return Err(RobotError::ConfigLength {
                expected: self.n_actuated,
                got: theta0.0.len(),
            });
        }
        if estimates.len() != setup.estimated.len() {
            return Err(RobotError::EstimateCount {
                robot: robot.name.clone(),
                expected: setup.estimated.len(),
                got: estimates.len(),
            });
        }
        if let Some(i) = theta0.0.iter().position(|v| !v.is_finite()) {
            return Err(RobotError::NonFiniteInput {
                robot: robot.name.clone(),
                what: format!(
                    "the encoder value of joint '{}' ({})",
                    robot.joints[robot.actuated[i]].name, theta0.0[i]
                ),
            });
        }
        let camera = Camera::resolve(robot, camera_pose)?;

        // The usable estimates, confidences normalised by their mean.
        let (used, mean_conf) = JointObservation::mean_confidence(estimates);
        for (slot, est) in setup.obs.iter_mut().zip(estimates) {
            *slot = est.filter(JointObservation::is_usable).map(|o| {
                (
                    Vector3::new(o.position[0], o.position[1], o.position[2]),
                    o.confidence / mean_conf,
                )
            });
        }
        let setup = &self.setup;
        let buf = &mut self.buf;
        let norm_sum: f64 = setup.obs.iter().flatten().map(|(_, c)| c).sum();
        let rms = |e: &Evaluation| {
            if norm_sum > 0.0 {
                (e.weighted_sq / norm_sum).sqrt()
            } else {
                0.0
            }
        };

        let initial = setup.evaluate(buf, robot, theta0, theta0, &camera, false)?;
        if used < setup.params.min_estimates {
            out.config.0.clear();
            out.config.0.extend_from_slice(&theta0.0);
            out.iterations = 0;
            out.residual_m = rms(&initial);
            out.initial_residual_m = rms(&initial);
            out.used = used;
            out.status = CorrectStatus::NotEnoughEstimates;
            return Ok(());
        }

        // Start from the encoders, the adjusted joints clamped into their limits.
        let theta = &mut self.theta;
        let trial = &mut self.trial;
        theta.0.copy_from_slice(&theta0.0);
        for (&i, lim) in setup.unknowns.iter().zip(&setup.limits) {
            if let Some((lo, hi)) = *lim {
                theta.0[i] = theta.0[i].clamp(lo, hi);
            }
        }
        let mut current = setup.evaluate(buf, robot, theta, theta0, &camera, true)?;
        setup.assemble(buf, theta, theta0);

        let n = setup.unknowns.len();
        let max_diag = (0..n).map(|k| buf.hess[(k, k)]).fold(0.0, f64::max);
        let lambda_floor = (1e-12 * max_diag).max(f64::MIN_POSITIVE);
        let lambda_ceiling = MAX_RELATIVE_DAMPING * max_diag;
        let mut lambda = (1e-6 * max_diag).max(lambda_floor);
        let mut iterations = 0;
        let mut status = CorrectStatus::MaxIterations;
        while iterations < setup.params.max_iterations {
            if n == 0 {
                status = CorrectStatus::Converged;
                break;
            }
            iterations += 1;
            setup.solve_step(buf, theta, lambda);

            // The trial configuration, clamped; its largest change decides convergence.
            trial.0.copy_from_slice(&theta.0);
            let mut largest: f64 = 0.0;
            for (k, (&i, lim)) in setup.unknowns.iter().zip(&setup.limits).enumerate() {
                let mut v = theta.0[i] + buf.step[k];
                if let Some((lo, hi)) = *lim {
                    v = v.clamp(lo, hi);
                }
                largest = largest.max((v - theta.0[i]).abs());
                trial.0[i] = v;
            }
            if largest < STEP_TOLERANCE {
                status = CorrectStatus::Converged;
                break;
            }
            let evaluated = setup.evaluate(buf, robot, trial, theta0, &camera, true)?;
            if evaluated.cost < current.cost {
                std::mem::swap(theta, trial);
                current = evaluated;
                setup.assemble(buf, theta, theta0);
                lambda = (lambda * 0.1).max(lambda_floor);
            } else {
                lambda *= 10.0;
                if lambda > lambda_ceiling {
                    status = CorrectStatus::Converged;
                    break;
                }
            }
        }
        out.config.0.clear();
        out.config.0.extend_from_slice(&theta.0);
        out.iterations = iterations;
        out.residual_m = rms(&current);
        out.initial_residual_m = rms(&initial);
        out.used = used;
        out.status = status;
        Ok(())
    }
}

impl Setup {
    /// Evaluates the cost at `q`: residuals, robust row weights and, with `jacobian`, the
    /// Jacobian rows of the used estimates.
    fn evaluate(
        &self,
        buf: &mut Buffers,
        robot: &Robot,
        q: &JointConfig,
        theta0: &JointConfig,
        camera: &Camera,
        jacobian: bool,
    ) -> Result<Evaluation, RobotError> {
        robot.forward_into(q, &mut buf.fwd)?;
        let fwd = &buf.fwd;
        let cam_inv = camera.pose(fwd).inverse();
        let frame = match camera {
            Camera::OnRobot(link) => Some(*link),
            Camera::Fixed(_) => None,
        };
        let rot_inv = cam_inv.rotation.to_rotation_matrix();
        let s2 = self.params.robust_scale_m * self.params.robust_scale_m;
        let inv_sp2 = 1.0 / (self.params.position_sigma_m * self.params.position_sigma_m);
        let mut data_cost = 0.0;
        let mut weighted_sq = 0.0;
        for (e, &j) in self.estimated.iter().enumerate() {
            let Some((p_hat, c)) = self.obs[e] else {
                buf.row_weight[e] = 0.0;
                continue;
            };
            let p: Point3<f64> = cam_inv * fwd.joint_point(j);
            let r = p_hat - p.coords;
            let r2 = r.norm_squared();
            data_cost += 0.5 * c * s2 * (r2 / s2).ln_1p() * inv_sp2;
            weighted_sq += c * r2;
            buf.row_weight[e] = c / (1.0 + r2 / s2) * inv_sp2;
            for k in 0..3 {
                buf.resid[3 * e + k] = r[k];
            }
            if jacobian {
                // With the camera link as frame, the point's velocity relative to the camera, in
                // the camera frame; for a fixed camera, rotated from the root into the camera frame.
                fwd.joint_jacobian_into(robot, j, frame, &mut buf.point_jac);
                let full = &buf.point_jac;
                for (u, &a) in self.unknowns.iter().enumerate() {
                    let col = Vector3::new(full[(0, a)], full[(1, a)], full[(2, a)]);
                    let col = if frame.is_some() { col } else { rot_inv * col };
                    for k in 0..3 {
                        buf.jac[(3 * e + k, u)] = col[k];
                    }
                }
            }
        }
        let inv_prior2 = 1.0 / (self.params.prior_sigma_rad * self.params.prior_sigma_rad);
        let prior_cost: f64 = self
            .unknowns
            .iter()
            .map(|&i| {
                let d = q.0[i] - theta0.0[i];
                0.5 * d * d * inv_prior2
            })
            .sum();
        Ok(Evaluation {
            cost: data_cost + prior_cost,
            weighted_sq,
        })
    }

    /// Builds the curvature and the negative gradient at `theta` from the last evaluation (which
    /// must have been at `theta`, with the Jacobian).
    fn assemble(&self, buf: &mut Buffers, theta: &JointConfig, theta0: &JointConfig) {
        let n = self.unknowns.len();
        for (e, &w) in buf.row_weight.iter().enumerate() {
            for row in 3 * e..3 * e + 3 {
                if w == 0.0 {
                    buf.resid[row] = 0.0;
                }
                for u in 0..n {
                    buf.wjac[(row, u)] = w * buf.jac[(row, u)];
                }
            }
        }
        buf.hess.gemm_tr(1.0, &buf.jac, &buf.wjac, 0.0);
        buf.grad.gemv_tr(1.0, &buf.wjac, &buf.resid, 0.0);
        let inv_prior2 = 1.0 / (self.params.prior_sigma_rad * self.params.prior_sigma_rad);
        for (u, &i) in self.unknowns.iter().enumerate() {
            buf.hess[(u, u)] += inv_prior2;
            buf.grad[u] -= (theta.0[i] - theta0.0[i]) * inv_prior2;
        }
    }

    /// Solves the damped system for the step into `buf.step`. Joints resting on a limit that the
    /// gradient pushes further out are held (their step is zero).
    fn solve_step(&self, buf: &mut Buffers, theta: &JointConfig, lambda: f64) {
        let n = self.unknowns.len();
        buf.system.copy_from(&buf.hess);
        buf.step.copy_from(&buf.grad);
        for u in 0..n {
            buf.system[(u, u)] += lambda;
            let Some((lo, hi)) = self.limits[u] else {
                continue;
            };
            let v = theta.0[self.unknowns[u]];
            let g = buf.grad[u];
            if (v >= hi - LIMIT_EPS && g > 0.0) || (v <= lo + LIMIT_EPS && g < 0.0) {
                for k in 0..n {
                    buf.system[(u, k)] = 0.0;
                    buf.system[(k, u)] = 0.0;
                }
                buf.system[(u, u)] = 1.0;
                buf.step[u] = 0.0;
            }
        }
        if !cholesky_solve(&mut buf.system, &mut buf.step) {
            buf.step.fill(0.0);
        }
    }
}

/// Solves `a x = b` for symmetric positive definite `a` with nalgebra's Cholesky: `b` becomes
/// `x`, and `a` keeps its storage (overwritten by the factor) so that a frame does not allocate.
/// False when `a` is not positive definite (then `a` is reallocated, zeroed).
fn cholesky_solve(a: &mut DMatrix<f64>, b: &mut DVector<f64>) -> bool {
    let n = a.nrows();
    let m = std::mem::replace(a, DMatrix::zeros(0, 0));
    match nalgebra::Cholesky::new(m) {
        Some(chol) => {
            chol.solve_mut(b);
            *a = chol.unpack_dirty();
            b.iter().all(|v| v.is_finite())
        }
        None => {
            *a = DMatrix::zeros(n, n);
            false
        }
    }
}

#[cfg(test)]
mod tests {
    /// Parameters for exact estimates: the position term dominates the encoder prior.
    fn exact_params() -> CorrectParams {
        CorrectParams {
            position_sigma_m: 0.005,
            ..CorrectParams::default()
        }
    }

    use std::collections::BTreeMap;
    use std::f64::consts::PI;

    use super::*;
    use crate::model::JointKind;
    use crate::spatial::look_at;

    /// A 4-joint arm (j1 continuous about z, j2 and j3 about y, j4 roll about z) with a finger,
    /// and a pan/tilt head carrying an optical camera frame that looks along +x.
    const URDF: &str = include_str!("../tests/data/testbot.urdf");

    /// The camera rides on the head; the arm joints are estimated.
    const DESC_HEAD_CAMERA: &str = include_str!("../tests/data/testbot_head_camera.toml");

    /// No camera link: the caller gives the camera pose.
    const DESC_FIXED_CAMERA: &str = include_str!("../tests/data/testbot_fixed_camera.toml");

    fn head_robot() -> Robot {
        Robot::from_text("test/testbot", URDF, Some(DESC_HEAD_CAMERA)).unwrap()
    }

    fn fixed_robot() -> Robot {
        Robot::from_text("test/testbot", URDF, Some(DESC_FIXED_CAMERA)).unwrap()
    }

    fn external_camera() -> Isometry3<f64> {
        look_at(
            Point3::new(0.0, -0.4, 1.3),
            Point3::new(0.6, 0.0, 0.8),
            Vector3::z(),
        )
    }

    fn config(robot: &Robot, values: &[(&str, f64)]) -> JointConfig {
        let named: BTreeMap<String, f64> =
            values.iter().map(|(n, v)| (n.to_string(), *v)).collect();
        JointConfig::from_named(robot, &JointConfig::zeros(robot), &named).unwrap()
    }

    fn truth(robot: &Robot) -> JointConfig {
        config(
            robot,
            &[
                ("head_pan", 0.1),
                ("head_tilt", 0.7),
                ("j1", 0.3),
                ("j2", 0.6),
                ("j3", 0.8),
                ("j4", 0.4),
                ("finger", 0.2),
            ],
        )
    }

    fn biased(q: &JointConfig, deg: f64) -> JointConfig {
        JointConfig(q.0.iter().map(|v| v + deg.to_radians()).collect())
    }

    fn perfect(
        robot: &Robot,
        q: &JointConfig,
        cam: Option<&Isometry3<f64>>,
    ) -> Vec<Option<JointObservation>> {
        joint_positions_in_camera(robot, q, cam)
            .unwrap()
            .into_iter()
            .map(|position| {
                Some(JointObservation {
                    position,
                    confidence: 1.0,
                })
            })
            .collect()
    }

    fn distances(
        robot: &Robot,
        a: &JointConfig,
        b: &JointConfig,
        cam: Option<&Isometry3<f64>>,
    ) -> Vec<f64> {
        let pa = joint_positions_in_camera(robot, a, cam).unwrap();
        let pb = joint_positions_in_camera(robot, b, cam).unwrap();
        pa.iter()
            .zip(&pb)
            .map(|(x, y)| (Vector3::from(*x) - Vector3::from(*y)).norm())
            .collect()
    }

    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len() as f64
    }

    fn idx(robot: &Robot, name: &str) -> usize {
        robot.actuated_index[robot.joint(name).unwrap()].unwrap()
    }

    #[test]
    fn setup_of_the_test_robots() {
        let robot = head_robot();
        let names = robot.estimated_names();
        assert_eq!(names, ["j1", "j2", "j3", "j4"]);
        assert_eq!(robot.camera_link, robot.link("camera_optical"));
        // The camera looks along +x of the base at zero tilt (optical z forward), y down.
        let fwd = robot.forward(&JointConfig::zeros(&robot)).unwrap();
        let cam = fwd.links[robot.camera_link.unwrap()];
        assert!((cam.rotation * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((cam.rotation * Vector3::y() + Vector3::z()).norm() < 1e-12);
        // Every arm joint is in front of the camera at the test pose.
        for p in joint_positions_in_camera(&robot, &truth(&robot), None).unwrap() {
            assert!(p[2] > 0.2, "{p:?}");
        }
        // The unknowns: the head (it moves the camera) and j1..j3; j4 and the finger move no
        // estimated joint point.
        let c = Corrector::new(&robot, exact_params()).unwrap();
        let unknowns: Vec<&str> = c
            .unknowns()
            .iter()
            .map(|&i| robot.joints[robot.actuated[i]].name.as_str())
            .collect();
        assert_eq!(unknowns, ["head_pan", "head_tilt", "j1", "j2", "j3"]);
        let fixed = fixed_robot();
        let c = Corrector::new(&fixed, exact_params()).unwrap();
        let unknowns: Vec<&str> = c
            .unknowns()
            .iter()
            .map(|&i| fixed.joints[fixed.actuated[i]].name.as_str())
            .collect();
        assert_eq!(unknowns, ["j1", "j2", "j3"]);
    }

    /// The Jacobian the corrector uses (from `Forward::joint_jacobian`) against central finite
    /// differences of the camera-frame joint positions, for both camera cases; actuated joints
    /// that are not unknowns have zero finite-difference columns.
    #[test]
    fn jacobian_matches_finite_differences() {
        for (robot, cam) in [
            (head_robot(), None),
            (fixed_robot(), Some(external_camera())),
        ] {
            let cam = cam.as_ref();
            let q = truth(&robot);
            let mut c = Corrector::new(&robot, exact_params()).unwrap();
            let m = robot.parts.estimated.len();
            c.setup.obs = vec![Some((Vector3::zeros(), 1.0)); m];
            let camera = Camera::resolve(&robot, cam).unwrap();
            c.setup
                .evaluate(&mut c.buf, &robot, &q, &q, &camera, true)
                .unwrap();
            let h = 1e-6;
            let mut checked = 0;
            for a in 0..robot.actuated.len() {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp.0[a] += h;
                qm.0[a] -= h;
                let pp = joint_positions_in_camera(&robot, &qp, cam).unwrap();
                let pm = joint_positions_in_camera(&robot, &qm, cam).unwrap();
                let column = c.unknowns().iter().position(|&i| i == a);
                for e in 0..m {
                    for k in 0..3 {
                        let fd = (pp[e][k] - pm[e][k]) / (2.0 * h);
                        let analytic = column.map_or(0.0, |u| c.buf.jac[(3 * e + k, u)]);
                        assert!(
                            (fd - analytic).abs() < 1e-6,
                            "{}: d p{e}[{k}] / d {}: finite differences {fd}, analytic {analytic}",
                            robot.name,
                            robot.joints[robot.actuated[a]].name
                        );
                        if column.is_some() && fd.abs() > 1e-3 {
                            checked += 1;
                        }
                    }
                }
            }
            // The comparison is not vacuous: many entries are far from zero.
            assert!(checked >= 10, "only {checked} non-zero entries");
        }
    }

    #[test]
    fn perfect_estimates_undo_an_encoder_bias() {
        for (robot, cam) in [
            (head_robot(), None),
            (fixed_robot(), Some(external_camera())),
        ] {
            let cam = cam.as_ref();
            let q_true = truth(&robot);
            let theta0 = biased(&q_true, 3.0);
            let estimates = perfect(&robot, &q_true, cam);
            let mut c = Corrector::new(&robot, exact_params()).unwrap();
            let r = c.correct(&robot, &theta0, &estimates, cam).unwrap();
            assert_eq!(r.status, CorrectStatus::Converged, "{r:?}");
            assert_eq!(r.used, 4);
            assert!(r.initial_residual_m > 0.01, "{r:?}");
            assert!(r.residual_m < 1e-3, "{r:?}");
            let before = distances(&robot, &theta0, &q_true, cam);
            let after = distances(&robot, &r.config, &q_true, cam);
            for (e, d) in after.iter().enumerate() {
                assert!(*d < 0.002, "{}: joint {e} off by {d} m", robot.name);
            }
            assert!(mean(&before) > 0.02, "{before:?}");
            for &i in c.unknowns() {
                let err = (r.config.0[i] - q_true.0[i]).abs().to_degrees();
                assert!(
                    err < 0.5,
                    "{}: {} off by {err} deg",
                    robot.name,
                    robot.joints[robot.actuated[i]].name
                );
            }
            // Joints that move nothing observed keep their encoder value.
            for name in ["j4", "finger"] {
                let i = idx(&robot, name);
                assert_eq!(r.config.0[i], theta0.0[i], "{name}");
            }
            // A reused corrector gives the same answer.
            let again = c.correct(&robot, &theta0, &estimates, cam).unwrap();
            assert_eq!(again, r);
        }
    }

    #[test]
    fn an_outlier_does_not_drag_the_pose() {
        let robot = head_robot();
        let q_true = truth(&robot);
        let theta0 = biased(&q_true, 3.0);
        let mut estimates = perfect(&robot, &q_true, None);
        // j3's estimate (a misclassified joint) half a metre off.
        let outlier = 2;
        let o = estimates[outlier].as_mut().unwrap();
        o.position[0] += 0.5;
        let mut c = Corrector::new(&robot, exact_params()).unwrap();
        let r = c.correct(&robot, &theta0, &estimates, None).unwrap();
        assert_eq!(r.used, 4);
        let before = mean(&distances(&robot, &theta0, &q_true, None));
        let after = mean(&distances(&robot, &r.config, &q_true, None));
        assert!(
            after < 0.5 * before,
            "mean joint error {after} m after correction, {before} m from the encoders"
        );
        // The outlier keeps its distance: it was not followed.
        let placed = joint_positions_in_camera(&robot, &r.config, None).unwrap();
        let est = Vector3::from(estimates[outlier].unwrap().position);
        assert!((Vector3::from(placed[outlier]) - est).norm() > 0.45);
        // Without the robust loss's help (a huge scale), the outlier drags the pose much further.
        let mut plain = Corrector::new(
            &robot,
            CorrectParams {
                robust_scale_m: 1e3,
                ..exact_params()
            },
        )
        .unwrap();
        let rp = plain.correct(&robot, &theta0, &estimates, None).unwrap();
        let after_plain = mean(&distances(&robot, &rp.config, &q_true, None));
        assert!(after_plain > 2.0 * after, "{after_plain} vs {after}");
    }

    #[test]
    fn limits_are_respected() {
        let robot = head_robot();
        // The estimates come from j3 = 1.3, beyond its upper limit 1.0, and j1 beyond pi (it is
        // continuous, so unbounded).
        let mut q_beyond = truth(&robot);
        q_beyond.0[idx(&robot, "j3")] = 1.3;
        q_beyond.0[idx(&robot, "j1")] = PI + 0.1;
        let estimates = perfect(&robot, &q_beyond, None);
        let mut theta0 = q_beyond.clone();
        theta0.0[idx(&robot, "j3")] = 0.9;
        theta0.0[idx(&robot, "j1")] = PI + 0.05;
        let mut c = Corrector::new(&robot, exact_params()).unwrap();
        let r = c.correct(&robot, &theta0, &estimates, None).unwrap();
        let j3 = r.config.0[idx(&robot, "j3")];
        assert!(j3 <= 1.0, "j3 = {j3}");
        assert!(j3 > 1.0 - 1e-6, "j3 = {j3}: it should rest on its limit");
        let j1 = r.config.0[idx(&robot, "j1")];
        assert!((j1 - (PI + 0.1)).abs() < 0.01, "j1 = {j1}");
        for (&j, v) in robot.actuated.iter().zip(&r.config.0) {
            let joint = &robot.joints[j];
            if joint.kind != JointKind::Continuous {
                assert!(
                    *v >= joint.limits.0 && *v <= joint.limits.1,
                    "{}",
                    joint.name
                );
            }
        }
        // An encoder reading beyond a limit is clamped too.
        let mut outside = theta0.clone();
        outside.0[idx(&robot, "j3")] = 1.2;
        let r = c.correct(&robot, &outside, &estimates, None).unwrap();
        assert!(r.config.0[idx(&robot, "j3")] <= 1.0);
    }

    #[test]
    fn too_few_estimates_return_the_encoders() {
        let robot = head_robot();
        let q_true = truth(&robot);
        let theta0 = biased(&q_true, 3.0);
        let mut estimates = perfect(&robot, &q_true, None);
        estimates[1] = None;
        estimates[3] = None;
        let mut c = Corrector::new(&robot, exact_params()).unwrap();
        let r = c.correct(&robot, &theta0, &estimates, None).unwrap();
        assert_eq!(r.status, CorrectStatus::NotEnoughEstimates);
        assert_eq!(r.config, theta0);
        assert_eq!(r.iterations, 0);
        assert_eq!(r.used, 2);
        assert_eq!(r.residual_m, r.initial_residual_m);
        // With min_estimates 2 the same input is corrected.
        let mut c2 = Corrector::new(
            &robot,
            CorrectParams {
                min_estimates: 2,
                ..exact_params()
            },
        )
        .unwrap();
        let r2 = c2.correct(&robot, &theta0, &estimates, None).unwrap();
        assert_ne!(r2.status, CorrectStatus::NotEnoughEstimates);
        assert!(r2.residual_m < r2.initial_residual_m);
    }

    #[test]
    fn bad_inputs() {
        let robot = head_robot();
        let q_true = truth(&robot);
        let theta0 = biased(&q_true, 3.0);
        let estimates = perfect(&robot, &q_true, None);
        let mut c = Corrector::new(&robot, exact_params()).unwrap();
        let reference = c.correct(&robot, &theta0, &estimates, None).unwrap();

        // A NaN estimate, or one with zero confidence, counts as missing.
        let mut missing = estimates.clone();
        missing[3] = None;
        let without = c.correct(&robot, &theta0, &missing, None).unwrap();
        assert_eq!(without.used, 3);
        for bad in [
            JointObservation {
                position: [f64::NAN, 0.0, 1.0],
                confidence: 1.0,
            },
            JointObservation {
                position: estimates[3].unwrap().position,
                confidence: 0.0,
            },
            JointObservation {
                position: estimates[3].unwrap().position,
                confidence: f64::NAN,
            },
        ] {
            let mut with_bad = estimates.clone();
            with_bad[3] = Some(bad);
            let r = c.correct(&robot, &theta0, &with_bad, None).unwrap();
            assert_eq!(r, without, "{bad:?}");
            assert!(r.residual_m.is_finite());
        }
        assert_eq!(reference.used, 4);

        // Wrong lengths.
        match c.correct(&robot, &theta0, &estimates[..3], None) {
            Err(RobotError::EstimateCount {
                expected: 4,
                got: 3,
                ..
            }) => {}
            other => panic!("expected EstimateCount, got {other:?}"),
        }
        let short = JointConfig(theta0.0[..3].to_vec());
        match c.correct(&robot, &short, &estimates, None) {
            Err(RobotError::ConfigLength { expected, got: 3 }) => {
                assert_eq!(expected, robot.actuated.len())
            }
            other => panic!("expected ConfigLength, got {other:?}"),
        }
        // A NaN encoder value is an error naming the joint.
        let mut nan = theta0.clone();
        nan.0[idx(&robot, "j2")] = f64::NAN;
        match c.correct(&robot, &nan, &estimates, None) {
            Err(e @ RobotError::NonFiniteInput { .. }) => {
                assert!(e.to_string().contains("j2"), "{e}")
            }
            other => panic!("expected NonFiniteInput, got {other:?}"),
        }
        // No camera link and no camera pose: an error naming the robot.
        let fixed = fixed_robot();
        let mut cf = Corrector::new(&fixed, exact_params()).unwrap();
        match cf.correct(&fixed, &theta0, &estimates, None) {
            Err(e @ RobotError::NoCameraPose { .. }) => {
                assert!(e.to_string().contains("testbot"), "{e}")
            }
            other => panic!("expected NoCameraPose, got {other:?}"),
        }
        assert!(matches!(
            joint_positions_in_camera(&fixed, &theta0, None),
            Err(RobotError::NoCameraPose { .. })
        ));
        // A corrector refuses another robot, and the same robot with another camera setup.
        let other = Robot::from_text(
            "test/otherbot",
            &URDF.replace("testbot", "otherbot"),
            Some(DESC_HEAD_CAMERA),
        )
        .unwrap();
        for wrong in [&other, &fixed] {
            match c.correct(wrong, &theta0, &estimates, Some(&external_camera())) {
                Err(e @ RobotError::CorrectorRobot { .. }) => {
                    assert!(e.to_string().contains("testbot"), "{e}")
                }
                other => panic!("expected CorrectorRobot, got {other:?}"),
            }
        }
        // Bad parameters.
        assert!(matches!(
            Corrector::new(
                &robot,
                CorrectParams {
                    prior_sigma_rad: 0.0,
                    ..exact_params()
                }
            ),
            Err(RobotError::CorrectParams(_))
        ));
    }

    /// The default robot (30 estimated joints, 24 actuated): a correction is well under 2 ms in
    /// release builds.
    #[test]
    fn default_robot_is_fast() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/dual_wam");
        let robot = Robot::load(&dir).unwrap();
        assert_eq!(robot.parts.estimated.len(), 30);
        // A pose inside the synthetic-data motion ranges, the head at its first camera pose.
        let mut named: BTreeMap<String, f64> = robot
            .synth_hints
            .motion_ranges_deg
            .iter()
            .map(|(n, [lo, hi])| (n.clone(), (0.3 * lo + 0.7 * hi).to_radians()))
            .collect();
        if let Some(pose) = robot.synth_hints.camera_poses.first() {
            for (n, v) in pose {
                named.insert(n.clone(), v.to_radians());
            }
        }
        let q_true =
            JointConfig::from_named(&robot, &JointConfig::mid_range(&robot), &named).unwrap();
        let theta0 = biased(&q_true, 3.0);
        // Estimates with a deterministic ~1 cm error.
        let mut estimates = perfect(&robot, &q_true, None);
        for (e, o) in estimates.iter_mut().enumerate() {
            let o = o.as_mut().unwrap();
            for k in 0..3 {
                o.position[k] += 0.01 * (((e * 3 + k) as f64) * 1.7).sin();
            }
            o.confidence = 0.5 + 0.5 * ((e as f64) * 0.9).cos().abs();
        }
        let mut c = Corrector::new(&robot, exact_params()).unwrap();
        let mut times = Vec::new();
        let mut result = None;
        for _ in 0..30 {
            let t = std::time::Instant::now();
            let r = c.correct(&robot, &theta0, &estimates, None).unwrap();
            times.push(t.elapsed().as_secs_f64());
            result = Some(r);
        }
        let r = result.unwrap();
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        eprintln!(
            "default robot: {} unknowns, {} iterations, {:?}, residual {:.4} m -> {:.4} m, median {:.0} us",
            c.unknowns().len(),
            r.iterations,
            r.status,
            r.initial_residual_m,
            r.residual_m,
            median * 1e6
        );
        assert_eq!(r.used, 30);
        let before = mean(&distances(&robot, &theta0, &q_true, None));
        let after = mean(&distances(&robot, &r.config, &q_true, None));
        assert!(after < 0.5 * before, "{after} vs {before}");
        if !cfg!(debug_assertions) {
            assert!(median < 2e-3, "median {median} s");
        }
    }
}
