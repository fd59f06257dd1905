//! The checks of a fit's inputs against the robot the fit was built for: sizes, lengths, finite
//! values.

use armpose_robot::{JointConfig, Robot};

use super::{DenseFit, FitFrame, Prior};
use crate::error::FitError;

impl DenseFit {
    pub(super) fn check_input(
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
}
