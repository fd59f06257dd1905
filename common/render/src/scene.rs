//! What is drawn: the robot's link geometry and the static scene, as triangle meshes with labels.

use std::sync::Arc;

use armpose_robot::{Forward, LinkId, Robot, TriMesh, Visual, label};
use nalgebra::Isometry3;

use crate::tessellate::shape_mesh;

/// Who carries a body: a robot link (moves with the joints) or the world (static scene).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Owner {
    Link(LinkId),
    World,
}

/// One rigid mesh with its part label, placed in its owner's frame.
#[derive(Debug, Clone)]
pub struct Body {
    pub mesh: Arc<TriMesh>,
    /// Pose of the mesh in the owner's frame (link frame, or the robot's root frame for the world).
    pub local: Isometry3<f64>,
    pub owner: Owner,
    /// Value written into the label image.
    pub label: u8,
}

/// Everything the renderer draws: the robot's bodies and the static scene's.
#[derive(Debug, Clone, Default)]
pub struct RenderScene {
    pub bodies: Vec<Body>,
}

impl RenderScene {
    /// The robot's visual geometry, labelled with its part table.
    pub fn robot(robot: &Robot) -> Self {
        let mut bodies = Vec::new();
        for (l, link) in robot.links.iter().enumerate() {
            for v in &link.visuals {
                bodies.push(Body {
                    mesh: shape_mesh(&v.shape),
                    local: v.origin,
                    owner: Owner::Link(l),
                    label: robot.parts.link_label(l),
                });
            }
        }
        RenderScene { bodies }
    }

    /// Adds static shapes (poses in the robot's root frame) as scene background.
    pub fn with_static(mut self, shapes: &[Visual]) -> Self {
        for v in shapes {
            self.bodies.push(Body {
                mesh: shape_mesh(&v.shape),
                local: v.origin,
                owner: Owner::World,
                label: label::BACKGROUND,
            });
        }
        self
    }

    /// The pose of every body in the root frame for a forward-kinematics result.
    pub fn world_poses(&self, fk: &Forward) -> Vec<Isometry3<f64>> {
        self.bodies
            .iter()
            .map(|b| match b.owner {
                Owner::Link(l) => fk.links[l] * b.local,
                Owner::World => b.local,
            })
            .collect()
    }

    /// Total number of triangles.
    pub fn triangles(&self) -> usize {
        self.bodies.iter().map(|b| b.mesh.len()).sum()
    }
}

impl RenderScene {
    /// Body poses for a scene without robot bodies; `None` if any body rides on a link.
    pub fn static_poses(&self) -> Option<Vec<Isometry3<f64>>> {
        self.bodies
            .iter()
            .map(|b| match b.owner {
                Owner::World => Some(b.local),
                Owner::Link(_) => None,
            })
            .collect()
    }
}
