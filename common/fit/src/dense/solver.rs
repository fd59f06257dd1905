//! The solver: damped Gauss-Newton (Levenberg-Marquardt) over the fixed budget of cost
//! evaluations, the verdict on its end point, and the image's own information about each
//! parameter.

use armpose_robot::{JointConfig, Robot};
use nalgebra::DMatrix;

use super::{
    CAMERA_PARAMETERS, DenseFit, DenseResult, DenseStatus, FitFrame, Prior, corrected_camera,
};
use crate::error::FitError;

impl DenseFit {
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

    /// The damped step `(H + lambda diag(H))^-1 g` into `buf.step` (to be subtracted).
    pub(super) fn solve_step(&mut self, lambda: f64) {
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
    pub(super) fn data_sigmas(&mut self, out: &mut [f64], free_camera: bool) {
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
