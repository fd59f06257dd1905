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
//!
//! This module holds what users see: the settings, the result, the estimates' type and
//! [`Corrector`], which checks its inputs and reports. `solver` holds the damped, limited
//! least-squares machinery (the unknowns, the cost, the normal equations and their Cholesky solve,
//! the iteration), `camera` the camera pose and the joint positions in the camera frame.

mod camera;
mod solver;
#[cfg(test)]
mod testbot;
#[cfg(test)]
mod tests;

pub use camera::{joint_positions_in_camera, joint_positions_in_camera_into};

use nalgebra::{Isometry3, Vector3};

use crate::error::RobotError;
use crate::kinematics::JointConfig;
use crate::model::{LinkId, Robot};
use camera::Camera;
use solver::{Buffers, Evaluation, Setup};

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

impl Corrector {
    /// A corrector for `robot` (it refuses other robots later). Fails when a parameter is out of
    /// range (non-positive or non-finite sigmas and scales).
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
        let setup = Setup::new(robot, params);
        let buf = Buffers::new(robot, &setup);
        Ok(Corrector {
            robot_name: robot.name.clone(),
            n_actuated: robot.actuated.len(),
            camera_link: robot.camera_link,
            setup,
            buf,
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

        let end = setup.minimise(
            buf,
            robot,
            theta0,
            &camera,
            &mut self.theta,
            &mut self.trial,
        )?;
        out.config.0.clear();
        out.config.0.extend_from_slice(&self.theta.0);
        out.iterations = end.iterations;
        out.residual_m = rms(&end.last);
        out.initial_residual_m = rms(&initial);
        out.used = used;
        out.status = end.status;
        Ok(())
    }
}
