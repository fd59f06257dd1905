//! The observed points: the robot pixels chosen for the fit (speckle left out, an even share per
//! part) and, for an external camera, the depth pixels of the static links.

use armpose_robot::{JointConfig, Robot};
use nalgebra::{Isometry3, Point3, Vector3};

use super::{DenseFit, FitFrame};
use crate::error::FitError;

impl DenseFit {
    /// The robot pixels with depth, back-projected, subsampled to the budget evenly within each
    /// part and with an equal share per part, so that a hand is not outweighed by an upper arm.
    pub(super) fn collect_points(&mut self, frame: &FitFrame<'_>) {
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
    pub(super) fn collect_static_points(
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
}
