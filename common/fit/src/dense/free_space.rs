//! The free-space term: model surface facing the camera where the image saw past it costs its
//! image distance to the nearest robot pixel (a distance transform of the labels).

use nalgebra::{Isometry3, Vector3};

use super::cost::Evaluation;
use super::{DenseFit, FitFrame, LabelGrid};

impl DenseFit {
    /// The chamfer distance (3-4 weights, in grid pixels) of every label-grid pixel to the
    /// nearest robot pixel.
    pub(super) fn distance_transform(&mut self, l: &LabelGrid<'_>) {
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

    /// Adds the free-space term at the camera pose `cam` (`cam_inv` its inverse), with the
    /// evaluation's robust loss `huber` (its value and weight), to `e` and the normal equations.
    pub(super) fn add_free_space(
        &mut self,
        frame: &FitFrame<'_>,
        cam: &Isometry3<f64>,
        cam_inv: &Isometry3<f64>,
        huber: impl Fn(f64) -> (f64, f64),
        e: &mut Evaluation,
    ) {
        let p = self.params;
        let inv_s2 = 1.0 / (p.point_sigma_m * p.point_sigma_m);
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
    }
}
