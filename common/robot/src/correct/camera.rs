//! The camera's pose for the correction (carried by the robot or fixed in its base frame) and the
//! estimated joints' positions in the camera frame.

use nalgebra::Isometry3;

use crate::error::RobotError;
use crate::kinematics::{Forward, JointConfig};
use crate::model::{LinkId, Robot};

/// Where the camera is: carried by the robot, or fixed in its base frame.
#[derive(Clone, Copy)]
pub(super) enum Camera {
    /// The camera frame is this link's: it moves with the joints.
    OnRobot(LinkId),
    /// The camera pose in the robot base frame, given by the caller.
    Fixed(Isometry3<f64>),
}

impl Camera {
    /// The robot's camera link if it has one, else `camera_pose`, which must then be given and
    /// finite.
    pub(super) fn resolve(
        robot: &Robot,
        camera_pose: Option<&Isometry3<f64>>,
    ) -> Result<Camera, RobotError> {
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
    pub(super) fn pose(&self, fwd: &Forward) -> Isometry3<f64> {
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

#[cfg(test)]
mod tests {
    use nalgebra::Point3;

    use super::super::testbot::{external_camera, fixed_robot, head_robot, truth};
    use super::*;

    /// With a fixed camera the points are the joint points seen from the given pose; a robot
    /// carrying its camera ignores a given pose; a non-finite pose is refused, `out` unchanged.
    #[test]
    fn joint_positions_follow_the_camera() {
        let fixed = fixed_robot();
        let q = truth(&fixed);
        let pose = external_camera();
        let fwd = fixed.forward(&q).unwrap();
        let points = joint_positions_in_camera(&fixed, &q, Some(&pose)).unwrap();
        assert_eq!(points.len(), fixed.parts.estimated.len());
        for (p, &j) in points.iter().zip(&fixed.parts.estimated) {
            assert!((pose * Point3::from(*p) - fwd.joint_point(j)).norm() < 1e-12);
        }

        let mut bad = pose;
        bad.translation.vector.x = f64::NAN;
        let head = head_robot();
        assert_eq!(
            joint_positions_in_camera(&head, &q, Some(&bad)).unwrap(),
            joint_positions_in_camera(&head, &q, None).unwrap()
        );

        let mut fk = Forward::default();
        let mut out = vec![[1.0, 2.0, 3.0]];
        let err = joint_positions_in_camera_into(&fixed, &q, Some(&bad), &mut fk, &mut out);
        assert!(
            matches!(err, Err(RobotError::NonFiniteInput { .. })),
            "{err:?}"
        );
        assert_eq!(out, [[1.0, 2.0, 3.0]]);
    }
}
