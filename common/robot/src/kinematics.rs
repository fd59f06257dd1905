//! Forward kinematics of links and joint-axis points, and positional Jacobians.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Matrix3xX, Point3, Translation3, UnitQuaternion, Vector3};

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
///
/// `Forward::default()` is empty; [`Robot::forward_into`] sizes it on first use and then writes
/// in place, so one `Forward` kept across calls spares the allocations of [`Robot::forward`].
#[derive(Debug, Clone, Default)]
pub struct Forward {
    /// Pose of each link in the root frame.
    pub links: Vec<Isometry3<f64>>,
    /// Pose of each joint frame (before the joint's own motion) in the root frame.
    pub joint_frames: Vec<Isometry3<f64>>,
    /// Each joint's value, mimics resolved (0 for fixed joints).
    pub values: Vec<f64>,
}

impl Forward {
    /// A forward-kinematics buffer already sized for `robot` (at the identity pose, all values 0),
    /// so that even the first [`Robot::forward_into`] does not allocate.
    pub fn for_robot(robot: &Robot) -> Forward {
        Forward {
            links: vec![Isometry3::identity(); robot.links.len()],
            joint_frames: vec![Isometry3::identity(); robot.joints.len()],
            values: vec![0.0; robot.joints.len()],
        }
    }
}

impl Robot {
    /// Each joint's value for an actuated configuration, mimic joints resolved, fixed joints 0.
    pub fn joint_values(&self, q: &JointConfig) -> Vec<f64> {
        let mut values = Vec::new();
        self.joint_values_into(q, &mut values);
        values
    }

    /// [`Robot::joint_values`] into `out` (resized to the number of joints; no allocation once its
    /// capacity suffices). `q` must have one value per actuated joint.
    pub fn joint_values_into(&self, q: &JointConfig, out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.joints.len(), 0.0);
        for (i, &j) in self.actuated.iter().enumerate() {
            out[j] = q.0[i];
        }
        for (j, joint) in self.joints.iter().enumerate() {
            if let Some(m) = joint.mimic {
                out[j] = m.multiplier * out[m.target] + m.offset;
            }
        }
    }

    /// Forward kinematics for a configuration.
    pub fn forward(&self, q: &JointConfig) -> Result<Forward, RobotError> {
        let mut out = Forward::default();
        self.forward_into(q, &mut out)?;
        Ok(out)
    }

    /// [`Robot::forward`] into `out`, reusing its vectors: they are resized to this robot on the
    /// first call (or for another robot) and written in place after that, without allocating.
    /// On error `out` is left unchanged.
    pub fn forward_into(&self, q: &JointConfig, out: &mut Forward) -> Result<(), RobotError> {
        if q.0.len() != self.actuated.len() {
            return Err(RobotError::ConfigLength {
                expected: self.actuated.len(),
                got: q.0.len(),
            });
        }
        self.joint_values_into(q, &mut out.values);
        let values = &out.values;
        let links = &mut out.links;
        let joint_frames = &mut out.joint_frames;
        links.clear();
        links.resize(self.links.len(), Isometry3::identity());
        joint_frames.clear();
        joint_frames.resize(self.joints.len(), Isometry3::identity());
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
        Ok(())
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
        self.point_jacobian_into(robot, point, link, frame, &mut jac);
        jac
    }

    /// [`Forward::point_jacobian`] into `out`, without temporaries: `out` is resized only when it
    /// is not 3 x actuated already, then overwritten.
    pub fn point_jacobian_into(
        &self,
        robot: &Robot,
        point: &Point3<f64>,
        link: LinkId,
        frame: Option<LinkId>,
        out: &mut Matrix3xX<f64>,
    ) {
        let n = robot.actuated.len();
        if out.ncols() == n {
            // On the slice: a plain memset (the matrix's own `fill` walks it element by element).
            out.as_mut_slice().fill(0.0);
        } else {
            *out = Matrix3xX::zeros(n);
        }
        self.add_velocity_field(robot, &robot.ancestors[link], point, 1.0, out);
        if let Some(f) = frame {
            self.add_velocity_field(robot, &robot.ancestors[f], point, -1.0, out);
            // Column by column through a stack matrix: the same products and sums, in the same
            // order, as `rt * jac` (nalgebra multiplies a 3-row product column by column too).
            let rt = self.links[f].rotation.inverse().to_rotation_matrix();
            let rt: &Matrix3<f64> = rt.matrix();
            for c in out.as_mut_slice().chunks_exact_mut(3) {
                let v: Vector3<f64> = rt * Vector3::new(c[0], c[1], c[2]);
                c.copy_from_slice(v.as_slice());
            }
        }
    }

    /// Positional Jacobian of joint `j`'s axis point (see [`Forward::point_jacobian`]).
    pub fn joint_jacobian(
        &self,
        robot: &Robot,
        j: JointId,
        frame: Option<LinkId>,
    ) -> Matrix3xX<f64> {
        let mut jac = Matrix3xX::zeros(robot.actuated.len());
        self.joint_jacobian_into(robot, j, frame, &mut jac);
        jac
    }

    /// [`Forward::joint_jacobian`] into `out` (see [`Forward::point_jacobian_into`]).
    pub fn joint_jacobian_into(
        &self,
        robot: &Robot,
        j: JointId,
        frame: Option<LinkId>,
        out: &mut Matrix3xX<f64>,
    ) {
        let p = self.joint_point(j);
        self.point_jacobian_into(robot, &p, robot.joints[j].parent, frame, out);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn dual_wam() -> Robot {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/dual_wam");
        Robot::load(&dir).unwrap()
    }

    /// A configuration with every actuated joint somewhere inside its range.
    fn config(robot: &Robot, k: usize) -> JointConfig {
        JointConfig(
            robot
                .actuated
                .iter()
                .enumerate()
                .map(|(i, &j)| {
                    let (lo, hi) = robot.joints[j].limits;
                    let s = 0.5 + 0.4 * ((i * 7 + k * 3) as f64 * 0.61).sin();
                    lo + s * (hi - lo)
                })
                .collect(),
        )
    }

    /// The buffer-reusing variants give the allocating ones' results to the last bit, and the
    /// rotated Jacobian equals the matrix product `R^T * J` it replaces.
    #[test]
    fn into_variants_match_to_the_last_bit() {
        let robot = dual_wam();
        let n = robot.actuated.len();
        let mut fk = Forward::default();
        let mut jac = Matrix3xX::zeros(0);
        let mut values = Vec::new();
        let frames: Vec<Option<LinkId>> = std::iter::once(None)
            .chain([robot.camera_link, Some(robot.links.len() - 1)])
            .collect();
        for k in 0..4 {
            let q = config(&robot, k);
            let fresh = robot.forward(&q).unwrap();
            robot.forward_into(&q, &mut fk).unwrap();
            assert_eq!(fk.links, fresh.links);
            assert_eq!(fk.joint_frames, fresh.joint_frames);
            assert_eq!(fk.values, fresh.values);
            robot.joint_values_into(&q, &mut values);
            assert_eq!(values, robot.joint_values(&q));
            for j in 0..robot.joints.len() {
                for &frame in &frames {
                    fk.joint_jacobian_into(&robot, j, frame, &mut jac);
                    assert_eq!(jac, fresh.joint_jacobian(&robot, j, frame));
                    // The former implementation: the velocity fields, then one matrix product.
                    let p = fresh.joint_point(j);
                    let mut old = Matrix3xX::zeros(n);
                    let link = robot.joints[j].parent;
                    fresh.add_velocity_field(&robot, &robot.ancestors[link], &p, 1.0, &mut old);
                    if let Some(f) = frame {
                        fresh.add_velocity_field(&robot, &robot.ancestors[f], &p, -1.0, &mut old);
                        let rt = fresh.links[f].rotation.inverse().to_rotation_matrix();
                        old = rt.matrix() * old;
                    }
                    assert_eq!(jac, old, "joint {j}, frame {frame:?}");
                }
            }
        }
        // A wrong length is refused and leaves the buffer as it was.
        let before = fk.clone();
        assert!(matches!(
            robot.forward_into(&JointConfig(vec![0.0; 3]), &mut fk),
            Err(RobotError::ConfigLength { got: 3, .. })
        ));
        assert_eq!(fk.links, before.links);
    }
}
