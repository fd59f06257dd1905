//! The cost and its normal equations at one point: the observed points against the nearest
//! link's distance grid, the free-space term (`free_space`), the joint estimates and
//! the prior; with the Jacobian rows of a point fixed on a link.

use armpose_robot::{JointConfig, JointObservation, LinkId, Robot};
use nalgebra::{Isometry3, Point3, Vector3};

use super::{CAMERA_PARAMETERS, DenseFit, FitFrame, Prior, corrected_camera};
use crate::error::FitError;

/// What one evaluation found.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Evaluation {
    pub(super) cost: f64,
    pub(super) inliers: usize,
    pub(super) inlier_sq: f64,
    pub(super) free_space_hits: usize,
}

impl DenseFit {
    /// Fills `row` (over the unknowns) with the derivative of `dir . x` for a point `p` (root
    /// frame) fixed on `link`, moving relative to the camera; `dir` in the root frame.
    pub(super) fn jacobian_row(&mut self, link: LinkId, p: &Vector3<f64>, dir: &Vector3<f64>) {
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
    pub(super) fn accumulate(&mut self, link: LinkId, weight: f64, r: f64) {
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
    pub(super) fn associate(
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
    pub(super) fn evaluate(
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
        self.add_free_space(frame, &cam, &cam_inv, huber, &mut e);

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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dense::{DenseParams, DepthImage, LabelGrid};
    use armpose_render::{DepthCamera, Intrinsics, RenderScene, SensorModel};
    use nalgebra::UnitQuaternion;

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
        let robot = Robot::load(armpose_models::PANDA_URDF).unwrap();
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
