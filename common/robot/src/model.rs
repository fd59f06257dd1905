//! The robot model: links, joints, the tree between them, and the part table.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Unit, Vector3};

use crate::description::PartTable;
use crate::error::RobotError;
use crate::geometry::Visual;

/// Index of a link in [`Robot::links`].
pub type LinkId = usize;
/// Index of a joint in [`Robot::joints`].
pub type JointId = usize;

/// How a joint moves its child.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

impl JointKind {
    /// The URDF name of the type.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
            JointKind::Fixed => "fixed",
        }
    }

    /// True for joints that rotate their child.
    pub fn is_rotational(self) -> bool {
        matches!(self, JointKind::Revolute | JointKind::Continuous)
    }
}

/// A joint that follows another: `q = multiplier * q_target + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mimic {
    pub target: JointId,
    pub multiplier: f64,
    pub offset: f64,
}

/// One link of the robot.
#[derive(Debug, Clone)]
pub struct Link {
    pub name: String,
    /// The joint whose child this link is; `None` for the root.
    pub parent_joint: Option<JointId>,
    /// Visual geometry in the link frame.
    pub visuals: Vec<Visual>,
}

/// One joint of the robot.
#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub parent: LinkId,
    pub child: LinkId,
    /// Pose of the joint frame in the parent link frame.
    pub origin: Isometry3<f64>,
    /// Motion axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Lower and upper limit (radians or metres); continuous joints have (-pi, pi) for sampling.
    pub limits: (f64, f64),
    /// Set when this joint follows another.
    pub mimic: Option<Mimic>,
}

impl Joint {
    /// True for a joint that moves and is driven by its own value (not fixed, not a mimic).
    pub fn is_actuated(&self) -> bool {
        self.kind != JointKind::Fixed && self.mimic.is_none()
    }

    /// Width of the joint's range.
    pub fn range(&self) -> f64 {
        self.limits.1 - self.limits.0
    }
}

/// A robot: the kinematic tree from its URDF plus the part table used for classification.
#[derive(Debug, Clone)]
pub struct Robot {
    /// The URDF's robot name.
    pub name: String,
    /// The URDF file it was loaded from.
    pub urdf_path: PathBuf,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
    /// The root link.
    pub root: LinkId,
    /// Joints in an order where every joint comes after the joint of its parent link.
    pub topo_order: Vec<JointId>,
    /// The actuated joints, in URDF order: the entries of a [`crate::JointConfig`].
    pub actuated: Vec<JointId>,
    /// For each joint, its index in `actuated`, if it is actuated.
    pub actuated_index: Vec<Option<usize>>,
    /// For each link, the moving joints on its path from the root, root first.
    pub ancestors: Vec<Vec<JointId>>,
    /// Parts, estimated joints and roles.
    pub parts: PartTable,
    /// The frame of the depth camera, when the robot carries one.
    pub camera_link: Option<LinkId>,
    /// Hints for synthetic data from the description.
    pub synth_hints: crate::description::SynthHints,
    link_by_name: HashMap<String, LinkId>,
    joint_by_name: HashMap<String, JointId>,
}

impl Robot {
    /// Loads a robot from a URDF file, a robot description (`.toml`), or a directory holding either.
    pub fn load(path: impl AsRef<Path>) -> Result<Robot, RobotError> {
        crate::description::load_robot(path.as_ref())
    }

    /// Loads a robot from URDF text and optional description text (models compiled into a binary);
    /// `source` names them in errors. Mesh paths resolve relative to `source`.
    pub fn from_text(
        source: &str,
        urdf: &str,
        description: Option<&str>,
    ) -> Result<Robot, RobotError> {
        crate::description::load_robot_from_text(source, urdf, description)
    }

    /// Builds the derived tables; called by the loader once links and joints are known.
    pub(crate) fn assemble(
        name: String,
        urdf_path: PathBuf,
        links: Vec<Link>,
        joints: Vec<Joint>,
        root: LinkId,
        topo_order: Vec<JointId>,
    ) -> Robot {
        let actuated: Vec<JointId> = (0..joints.len())
            .filter(|&j| joints[j].is_actuated())
            .collect();
        let mut actuated_index = vec![None; joints.len()];
        for (i, &j) in actuated.iter().enumerate() {
            actuated_index[j] = Some(i);
        }
        let mut ancestors = vec![Vec::new(); links.len()];
        for &j in &topo_order {
            let joint = &joints[j];
            let mut chain = ancestors[joint.parent].clone();
            if joint.kind != JointKind::Fixed {
                chain.push(j);
            }
            ancestors[joint.child] = chain;
        }
        let link_by_name = links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.clone(), i))
            .collect();
        let joint_by_name = joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.clone(), i))
            .collect();
        Robot {
            name,
            urdf_path,
            links,
            joints,
            root,
            topo_order,
            actuated,
            actuated_index,
            ancestors,
            parts: PartTable::default(),
            camera_link: None,
            synth_hints: Default::default(),
            link_by_name,
            joint_by_name,
        }
    }

    /// The link with this name.
    pub fn link(&self, name: &str) -> Option<LinkId> {
        self.link_by_name.get(name).copied()
    }

    /// The joint with this name.
    pub fn joint(&self, name: &str) -> Option<JointId> {
        self.joint_by_name.get(name).copied()
    }

    /// The joint with this name, or an error naming it.
    pub fn require_joint(&self, name: &str) -> Result<JointId, RobotError> {
        self.joint(name)
            .ok_or_else(|| RobotError::UnknownJoint(name.to_string()))
    }

    /// Names of the actuated joints, in configuration order.
    pub fn actuated_names(&self) -> Vec<&str> {
        self.actuated
            .iter()
            .map(|&j| self.joints[j].name.as_str())
            .collect()
    }

    /// The names of the joints estimated from the image, in the order of `parts.estimated`.
    pub fn estimated_names(&self) -> Vec<&str> {
        self.parts
            .estimated
            .iter()
            .map(|&j| self.joints[j].name.as_str())
            .collect()
    }

    /// The table hash that identifies this robot to every stage (see [`crate::hash`]).
    pub fn table_hash(&self) -> String {
        crate::hash::table_hash(self)
    }

    /// The limits of actuated joint `i` (index into [`Robot::actuated`]); `None` for a
    /// continuous joint, which has none.
    pub fn bounded_limits(&self, i: usize) -> Option<(f64, f64)> {
        let joint = &self.joints[self.actuated[i]];
        (joint.kind != JointKind::Continuous).then_some(joint.limits)
    }

    /// Total number of triangles of mesh geometry (for reports).
    pub fn mesh_triangles(&self) -> usize {
        self.links
            .iter()
            .flat_map(|l| &l.visuals)
            .map(|v| match &v.shape {
                crate::Shape::Mesh { mesh, .. } => mesh.len(),
                _ => 0,
            })
            .sum()
    }
}
