//! Forward kinematics of links and joint-axis points, and positional Jacobians.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3xX, Point3, Translation3, UnitQuaternion, Vector3};

use crate::error::RobotError;
use crate::model::{JointId, JointKind, LinkId, Robot};

/// Values of the actuated joints, in [`Robot::actuated`] order (radians or metres).
#[derive(Debug, Clone, PartialEq)]
pub struct JointConfig(pub Vec<f64>);

impl JointConfig {
    /// All actuated joints at zero.
    pub fn zeros(robot: &Robot) -> Self {
        JointConfig(vec![0.0; robot.actuated.len()])
    }

    /// The middle of every actuated joint's range (a safe neutral pose).
    pub fn mid_range(robot: &Robot) -> Self {
        JointConfig(
            robot
                .actuated
                .iter()
                .map(|&j| 0.5 * (robot.joints[j].limits.0 + robot.joints[j].limits.1))
                .collect(),
        )
    }

    /// A configuration from joint names; actuated joints not named stay at `base`'s value.
    /// Names of mimic joints are refused: set the joint they follow.
    pub fn from_named(
        robot: &Robot,
        base: &JointConfig,
        values: &BTreeMap<String, f64>,
    ) -> Result<Self, RobotError> {
        if base.0.len() != robot.actuated.len() {
            return Err(RobotError::ConfigLength {
                expected: robot.actuated.len(),
                got: base.0.len(),
            });
        }
        let mut q = base.clone();
        for (name, &v) in values {
            let j = robot.require_joint(name)?;
            match robot.actuated_index[j] {
                Some(i) => q.0[i] = v,
                None => {
                    return Err(RobotError::UnknownJoint(format!(
                        "{name} (not an actuated joint)"
                    )));
                }
            }
        }
        Ok(q)
    }

    /// Every moving joint's value by name, mimic joints included.
    pub fn to_named(&self, robot: &Robot) -> BTreeMap<String, f64> {
        let values = robot.joint_values(self);
        robot
            .joints
            .iter()
            .enumerate()
            .filter(|(_, j)| j.kind != JointKind::Fixed)
            .map(|(i, j)| (j.name.clone(), values[i]))
            .collect()
    }

    /// Clamps every value into its joint's limits.
    pub fn clamp_to_limits(&mut self, robot: &Robot) {
        for (v, &j) in self.0.iter_mut().zip(&robot.actuated) {
            let (lo, hi) = robot.joints[j].limits;
            *v = v.clamp(lo, hi);
        }
    }
}

/// The result of forward kinematics: every link's pose and every joint frame, in the root frame.
#[derive(Debug, Clone)]
pub struct Forward {
    /// Pose of each link in the root frame.
    pub links: Vec<Isometry3<f64>>,
    /// Pose of each joint frame (before the joint's own motion) in the root frame.
    pub joint_frames: Vec<Isometry3<f64>>,
    /// Each joint's value, mimics resolved (0 for fixed joints).
    pub values: Vec<f64>,
}

impl Robot {
    /// Each joint's value for an actuated configuration, mimic joints resolved, fixed joints 0.
    pub fn joint_values(&self, q: &JointConfig) -> Vec<f64> {
        let mut values = vec![0.0; self.joints.len()];
        for (i, &j) in self.actuated.iter().enumerate() {
            values[j] = q.0[i];
        }
        for (j, joint) in self.joints.iter().enumerate() {
            if let Some(m) = joint.mimic {
                values[j] = m.multiplier * values[m.target] + m.offset;
            }
        }
        values
    }

    /// Forward kinematics for a configuration.
    pub fn forward(&self, q: &JointConfig) -> Result<Forward, RobotError> {
        if q.0.len() != self.actuated.len() {
            return Err(RobotError::ConfigLength {
                expected: self.actuated.len(),
                got: q.0.len(),
            });
        }
        let values = self.joint_values(q);
        let mut links = vec![Isometry3::identity(); self.links.len()];
        let mut joint_frames = vec![Isometry3::identity(); self.joints.len()];
        for &j in &self.topo_order {
            let joint = &self.joints[j];
            let frame = links[joint.parent] * joint.origin;
            let motion = match joint.kind {
                JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&joint.axis, values[j]),
                ),
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(joint.axis.into_inner() * values[j]),
                    UnitQuaternion::identity(),
                ),
                JointKind::Fixed => Isometry3::identity(),
            };
            joint_frames[j] = frame;
            links[joint.child] = frame * motion;
        }
        Ok(Forward {
            links,
            joint_frames,
            values,
        })
    }
}

impl Forward {
    /// The joint-axis point of joint `j` (origin of its joint frame) in the root frame.
    pub fn joint_point(&self, j: JointId) -> Point3<f64> {
        Point3::from(self.joint_frames[j].translation.vector)
    }

    /// The motion axis of joint `j` in the root frame.
    pub fn joint_axis(&self, robot: &Robot, j: JointId) -> Vector3<f64> {
        self.joint_frames[j].rotation * robot.joints[j].axis.into_inner()
    }

    /// Positional Jacobian (3 x actuated) of a point fixed on `link`, given in the root frame at this
    /// configuration. With `frame`, the point's velocity is taken relative to that link's frame and
    /// expressed in it (for example the camera frame); without, in the root frame.
    pub fn point_jacobian(
        &self,
        robot: &Robot,
        point: &Point3<f64>,
        link: LinkId,
        frame: Option<LinkId>,
    ) -> Matrix3xX<f64> {
        let mut jac = Matrix3xX::zeros(robot.actuated.len());
        self.add_velocity_field(robot, &robot.ancestors[link], point, 1.0, &mut jac);
        if let Some(f) = frame {
            self.add_velocity_field(robot, &robot.ancestors[f], point, -1.0, &mut jac);
            let rt = self.links[f].rotation.inverse().to_rotation_matrix();
            jac = rt.matrix() * jac;
        }
        jac
    }

    /// Positional Jacobian of joint `j`'s axis point (see [`Forward::point_jacobian`]).
    pub fn joint_jacobian(
        &self,
        robot: &Robot,
        j: JointId,
        frame: Option<LinkId>,
    ) -> Matrix3xX<f64> {
        let p = self.joint_point(j);
        self.point_jacobian(robot, &p, robot.joints[j].parent, frame)
    }

    /// Adds `sign` times the velocity, at `point`, of a body moved by `chain`, per actuated joint.
    fn add_velocity_field(
        &self,
        robot: &Robot,
        chain: &[JointId],
        point: &Point3<f64>,
        sign: f64,
        jac: &mut Matrix3xX<f64>,
    ) {
        for &k in chain {
            let joint = &robot.joints[k];
            let (col, factor) = match (robot.actuated_index[k], joint.mimic) {
                (Some(i), _) => (i, 1.0),
                (None, Some(m)) => match robot.actuated_index[m.target] {
                    Some(i) => (i, m.multiplier),
                    None => continue,
                },
                (None, None) => continue,
            };
            let axis = self.joint_axis(robot, k);
            let v = if joint.kind.is_rotational() {
                axis.cross(&(point - self.joint_point(k)))
            } else {
                axis
            };
            let mut c = jac.column_mut(col);
            c += v * (sign * factor);
        }
    }
}
