//! Triangle meshes of the URDF primitives, with parry's tessellation, fine enough that the chord
//! error stays under a tolerance.

use std::sync::Arc;

use armpose_robot::{Shape, TriMesh};
use parry3d::shape::{Ball, Capsule, Cuboid, Cylinder};

/// Largest distance between a curved surface and its tessellation, metres.
pub const CHORD_TOLERANCE: f64 = 1e-4;

/// Segments around a circle of `radius` for a chord error under [`CHORD_TOLERANCE`].
pub fn segments(radius: f64) -> u32 {
    if radius <= CHORD_TOLERANCE {
        return 8;
    }
    let half_angle = (1.0 - CHORD_TOLERANCE / radius).acos();
    ((std::f64::consts::PI / half_angle).ceil() as u32).clamp(12, 256)
}

/// The triangles of a shape, in the shape's own frame (URDF conventions: cylinders along z).
pub fn shape_mesh(shape: &Shape) -> Arc<TriMesh> {
    let from_parry = |(v, i): (Vec<parry3d::math::Vector>, Vec<[u32; 3]>), y_to_z: bool| {
        let vertices = v
            .iter()
            .map(|p| {
                if y_to_z {
                    [p.x, -p.z, p.y]
                } else {
                    [p.x, p.y, p.z]
                }
            })
            .collect();
        Arc::new(TriMesh {
            vertices,
            triangles: i,
        })
    };
    match shape {
        Shape::Mesh { mesh, .. } => mesh.clone(),
        Shape::Box { size } => from_parry(
            Cuboid::new(parry3d::math::Vector::new(
                size[0] as f32 / 2.0,
                size[1] as f32 / 2.0,
                size[2] as f32 / 2.0,
            ))
            .to_trimesh(),
            false,
        ),
        Shape::Cylinder { radius, length } => from_parry(
            Cylinder::new(*length as f32 / 2.0, *radius as f32).to_trimesh(segments(*radius)),
            true,
        ),
        Shape::Sphere { radius } => {
            let n = segments(*radius);
            from_parry(
                Ball::new(*radius as f32).to_trimesh(n, n.div_ceil(2)),
                false,
            )
        }
        Shape::Capsule { radius, length } => {
            let n = segments(*radius);
            from_parry(
                Capsule::new_y(*length as f32 / 2.0, *radius as f32).to_trimesh(n, n.div_ceil(2)),
                true,
            )
        }
    }
}
