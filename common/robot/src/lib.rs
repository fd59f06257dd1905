//! The robot: its URDF model, geometry, part table, forward kinematics and Jacobians; and the depth
//! camera's intrinsics ([`Intrinsics`]), which the dataset and the renderer share.
//!
//! Conventions used across armpose (written down once, here):
//! - A pose is the child frame expressed in the parent frame (`T_parent_child`), so
//!   `p_parent = T_parent_child * p_child`.
//! - Angles are radians, lengths metres, unless a name says otherwise (`_deg`, `_mm`).
//! - A joint's position ("joint-axis point") is the origin of its URDF joint frame, a point on its axis.
//! - The camera frame is optical: x right, y down, z forward; depth is z along the optical axis.

pub mod correct;
pub mod description;
pub mod error;
pub mod geometry;
pub mod hash;
pub mod intrinsics;
pub mod kinematics;
pub mod model;
pub mod skeleton;
pub mod spatial;
mod urdf;

pub use correct::{
    CorrectParams, CorrectStatus, Correction, Corrector, JointObservation,
    joint_positions_in_camera, joint_positions_in_camera_into,
};
pub use description::{Description, Part, PartTable, label};
pub use error::{ALLOW_OUTSIDE_MESHES_ENV, RobotError};
pub use geometry::{Shape, TriMesh, Visual};
pub use intrinsics::Intrinsics;
pub use kinematics::{Forward, JointConfig};
pub use model::{Joint, JointId, JointKind, Link, LinkId, Mimic, Robot};
pub use skeleton::Bone;
pub use urdf::{MAX_LINKS, MAX_URDF_BYTES, MAX_XML_DEPTH, MAX_XML_NODES};
