//! The damped, limited Gauss-Newton (Levenberg-Marquardt) machinery behind
//! [`Corrector`](super::Corrector): which joints are unknowns, the robust cost and its Jacobian,
//! the damped normal equations, their Cholesky solve, and the iteration that takes a step only
//! when it lowers the cost.

use nalgebra::{DMatrix, DVector, Matrix3xX, Point3, Vector3};

use super::camera::Camera;
use super::{CorrectParams, CorrectStatus};
use crate::error::RobotError;
use crate::kinematics::{Forward, JointConfig};
use crate::model::{JointId, Robot};

/// A step whose largest joint change is below this (radians or metres) ends the optimisation.
const STEP_TOLERANCE: f64 = 1e-5;
/// Damping beyond this (relative to the largest curvature) means no step can lower the cost.
const MAX_RELATIVE_DAMPING: f64 = 1e10;
/// A joint this close to a limit counts as resting on it.
const LIMIT_EPS: f64 = 1e-12;

/// What stays fixed during one correction.
#[derive(Debug, Clone)]
pub(super) struct Setup {
    pub(super) params: CorrectParams,
    /// The estimated joints (`PartTable::estimated`).
    pub(super) estimated: Vec<JointId>,
    /// The adjusted joints, as indices into `Robot::actuated`.
    pub(super) unknowns: Vec<usize>,
    /// Per unknown, its limits; `None` for continuous joints.
    limits: Vec<Option<(f64, f64)>>,
    /// Per estimate: position in the camera frame and normalised confidence, if usable.
    pub(super) obs: Vec<Option<(Vector3<f64>, f64)>>,
}

/// Preallocated work space.
#[derive(Debug, Clone)]
pub(super) struct Buffers {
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
pub(super) struct Evaluation {
    cost: f64,
    /// `sum c_j |r_j|^2`, for the RMS residual.
    pub(super) weighted_sq: f64,
}

/// How an iteration ended.
#[derive(Debug, Clone, Copy)]
pub(super) struct Outcome {
    /// The cost at the configuration reached.
    pub(super) last: Evaluation,
    /// Linear solves done (accepted and rejected steps).
    pub(super) iterations: u32,
    /// Converged or out of iterations.
    pub(super) status: CorrectStatus,
}

impl Buffers {
    /// Work space sized for `setup` on `robot`.
    pub(super) fn new(robot: &Robot, setup: &Setup) -> Buffers {
        let (m, n) = (setup.estimated.len(), setup.unknowns.len());
        Buffers {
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
        }
    }
}

impl Setup {
    /// The fixed part of the problem for `robot`: its estimated joints and the unknowns, the
    /// actuated joints that move an estimated joint point or the robot-carried camera (directly
    /// or through a mimic joint), with their limits.
    pub(super) fn new(robot: &Robot, params: CorrectParams) -> Setup {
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
        Setup {
            params,
            obs: vec![None; estimated.len()],
            estimated,
            unknowns,
            limits,
        }
    }

    /// Minimises the cost from the encoder reading `theta0` (actuated order), with `self.obs`
    /// filled: `theta` ends at the best configuration found (the unknowns within their limits,
    /// every other joint at its encoder value); `trial` is work space. Both are `theta0`'s length.
    pub(super) fn minimise(
        &self,
        buf: &mut Buffers,
        robot: &Robot,
        theta0: &JointConfig,
        camera: &Camera,
        theta: &mut JointConfig,
        trial: &mut JointConfig,
    ) -> Result<Outcome, RobotError> {
        // Start from the encoders, the adjusted joints clamped into their limits.
        theta.0.copy_from_slice(&theta0.0);
        for (&i, lim) in self.unknowns.iter().zip(&self.limits) {
            if let Some((lo, hi)) = *lim {
                theta.0[i] = theta.0[i].clamp(lo, hi);
            }
        }
        let mut current = self.evaluate(buf, robot, theta, theta0, camera, true)?;
        self.assemble(buf, theta, theta0);

        let n = self.unknowns.len();
        let max_diag = (0..n).map(|k| buf.hess[(k, k)]).fold(0.0, f64::max);
        let lambda_floor = (1e-12 * max_diag).max(f64::MIN_POSITIVE);
        let lambda_ceiling = MAX_RELATIVE_DAMPING * max_diag;
        let mut lambda = (1e-6 * max_diag).max(lambda_floor);
        let mut iterations = 0;
        let mut status = CorrectStatus::MaxIterations;
        while iterations < self.params.max_iterations {
            if n == 0 {
                status = CorrectStatus::Converged;
                break;
            }
            iterations += 1;
            self.solve_step(buf, theta, lambda);

            // The trial configuration, clamped; its largest change decides convergence.
            trial.0.copy_from_slice(&theta.0);
            let mut largest: f64 = 0.0;
            for (k, (&i, lim)) in self.unknowns.iter().zip(&self.limits).enumerate() {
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
            let evaluated = self.evaluate(buf, robot, trial, theta0, camera, true)?;
            if evaluated.cost < current.cost {
                std::mem::swap(theta, trial);
                current = evaluated;
                self.assemble(buf, theta, theta0);
                lambda = (lambda * 0.1).max(lambda_floor);
            } else {
                lambda *= 10.0;
                if lambda > lambda_ceiling {
                    status = CorrectStatus::Converged;
                    break;
                }
            }
        }
        Ok(Outcome {
            last: current,
            iterations,
            status,
        })
    }

    /// Evaluates the cost at `q`: residuals, robust row weights and, with `jacobian`, the
    /// Jacobian rows of the used estimates.
    pub(super) fn evaluate(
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

/// Solves `a x = b` for symmetric positive definite `a` (only its lower triangle is read) with
/// nalgebra's Cholesky, in the storage of `a` and `b`: `a` becomes the factor (its strict upper
/// triangle garbage) and `b` becomes `x`, so that no solve allocates, whatever its outcome. False
/// when `a` is not positive definite (then `b` is unchanged) or `x` is not finite.
fn cholesky_solve(a: &mut DMatrix<f64>, b: &mut DVector<f64>) -> bool {
    // `Cholesky` takes its matrix by value: `a`'s storage is lent to it (the 0 x 0 placeholder
    // does not allocate) and taken back as the factor. `new_unchecked` rather than `new`, which
    // drops the matrix when it fails: its pivots are the same arithmetic, and a pivot `new` would
    // refuse (zero, negative or NaN) leaves a diagonal entry of the factor that is not positive.
    let chol = nalgebra::Cholesky::new_unchecked(std::mem::replace(a, DMatrix::zeros(0, 0)));
    let factor = chol.l_dirty();
    let definite = (0..factor.nrows()).all(|j| factor[(j, j)] > 0.0);
    if definite {
        chol.solve_mut(b);
    }
    *a = chol.unpack_dirty();
    definite && b.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use nalgebra::{Cholesky, DMatrix, DVector, Vector3};

    use super::super::Corrector;
    use super::super::camera::Camera;
    use super::super::camera::joint_positions_in_camera;
    use super::super::testbot::{exact_params, external_camera, fixed_robot, head_robot, truth};
    use super::cholesky_solve;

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

    /// On a positive definite system the in-place solve is nalgebra's checked one to the last
    /// bit; otherwise it refuses exactly when nalgebra's checked factorisation does. Either way
    /// the matrix keeps its storage.
    #[test]
    fn cholesky_solve_is_nalgebras_in_place() {
        let b = DVector::from_column_slice(&[1.0, -2.0, 0.5]);
        let spd = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let expected = Cholesky::new(spd.clone()).unwrap().solve(&b);
        let (mut a, mut x) = (spd.clone(), b.clone());
        let storage = a.as_ptr();
        assert!(cholesky_solve(&mut a, &mut x));
        assert_eq!(x, expected);
        assert_eq!(a.as_ptr(), storage);
        assert_eq!((a.nrows(), a.ncols()), (3, 3));
        assert!((&spd * &x - &b).norm() < 1e-12);

        let indefinite =
            DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let singular =
            DMatrix::from_row_slice(3, 3, &[1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let mut nan = spd.clone();
        nan[(1, 1)] = f64::NAN;
        for (what, m) in [
            ("indefinite", indefinite),
            ("singular", singular),
            ("NaN", nan),
        ] {
            assert!(Cholesky::new(m.clone()).is_none(), "{what}");
            let (mut a, mut x) = (m, b.clone());
            let storage = a.as_ptr();
            assert!(!cholesky_solve(&mut a, &mut x), "{what}");
            assert_eq!(x, b, "{what}: the right-hand side is left alone");
            assert_eq!(a.as_ptr(), storage, "{what}");
        }
    }
}
