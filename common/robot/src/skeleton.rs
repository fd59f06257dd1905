//! The estimated joints' skeleton: which pairs of estimated joints keep a fixed distance whatever
//! the pose, so that joint estimates can be checked against each other.

use crate::kinematics::JointConfig;
use crate::model::Robot;

/// One rigid link between two estimated joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bone {
    /// The nearer-to-the-root joint, as an index into `robot.parts.estimated`.
    pub parent: usize,
    /// The other joint, likewise.
    pub child: usize,
    /// Their distance, metres: the same in every pose.
    pub length_m: f64,
}

impl Robot {
    /// The bones between estimated joints: a joint and the nearest moving joint above it, when
    /// that one is estimated and rotates (a rotation about an axis through a joint's point keeps
    /// every distance to that point). Joints with no such neighbour are left unlinked.
    pub fn estimated_bones(&self) -> Vec<Bone> {
        let index_of = |j: usize| self.parts.estimated.iter().position(|&e| e == j);
        let Ok(fk) = self.forward(&JointConfig::zeros(self)) else {
            return Vec::new();
        };
        let mut bones = Vec::new();
        for (child, &j) in self.parts.estimated.iter().enumerate() {
            let Some(&above) = self.ancestors[self.joints[j].parent].last() else {
                continue;
            };
            let rotates = self.joints[above].kind.is_rotational();
            if let (true, Some(parent)) = (rotates, index_of(above)) {
                let length_m = (fk.joint_point(j) - fk.joint_point(above)).norm();
                bones.push(Bone {
                    parent,
                    child,
                    length_m,
                });
            }
        }
        bones
    }
}
