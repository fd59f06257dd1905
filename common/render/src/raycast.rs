//! The reference renderer: one parry ray per pixel against every body's exact shape.
//! Slow, simple and independent of the rasteriser, so that tests can check one against the other.

use armpose_robot::{Robot, Shape};
use nalgebra::Isometry3;
use parry3d::math::{Pose, Vector};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{Ball, Capsule, Cuboid, Cylinder, TriMesh};
use rayon::prelude::*;

use crate::raster::DepthImage;
use armpose_robot::Intrinsics;

/// A shape that parry can cast rays against, with the label it gives.
pub struct RayBody {
    shape: Box<dyn RayCast + Send + Sync>,
    /// Rotation that turns the URDF shape frame into parry's (cylinders along y in parry).
    fix: Isometry3<f64>,
    pub label: u8,
}

impl RayBody {
    /// The exact parry shape of a URDF shape.
    pub fn new(shape: &Shape, label: u8) -> Option<Self> {
        let y_up = Isometry3::rotation(nalgebra::Vector3::x() * std::f64::consts::FRAC_PI_2);
        let (shape, fix): (Box<dyn RayCast + Send + Sync>, _) = match shape {
            Shape::Box { size } => (
                Box::new(Cuboid::new(Vector::new(
                    size[0] as f32 / 2.0,
                    size[1] as f32 / 2.0,
                    size[2] as f32 / 2.0,
                ))),
                Isometry3::identity(),
            ),
            Shape::Cylinder { radius, length } => (
                Box::new(Cylinder::new(*length as f32 / 2.0, *radius as f32)),
                y_up,
            ),
            Shape::Capsule { radius, length } => (
                Box::new(Capsule::new_y(*length as f32 / 2.0, *radius as f32)),
                y_up,
            ),
            Shape::Sphere { radius } => {
                (Box::new(Ball::new(*radius as f32)), Isometry3::identity())
            }
            Shape::Mesh { mesh, .. } => {
                let v = mesh
                    .vertices
                    .iter()
                    .map(|p| Vector::new(p[0], p[1], p[2]))
                    .collect();
                (
                    Box::new(TriMesh::new(v, mesh.triangles.clone()).ok()?),
                    Isometry3::identity(),
                )
            }
        };
        Some(RayBody { shape, fix, label })
    }
}

/// The bodies of a robot's visual geometry, for [`render_reference`], with each body's link.
pub fn robot_bodies(robot: &Robot) -> Vec<(usize, Isometry3<f64>, RayBody)> {
    let mut out = Vec::new();
    for (l, link) in robot.links.iter().enumerate() {
        for v in &link.visuals {
            if let Some(b) = RayBody::new(&v.shape, robot.parts.link_label(l)) {
                out.push((l, v.origin, b));
            }
        }
    }
    out
}

/// Casts one ray per pixel against every body (poses in the root frame) from `camera`.
pub fn render_reference(
    bodies: &[(&RayBody, Isometry3<f64>)],
    camera: &Isometry3<f64>,
    intr: &Intrinsics,
) -> DepthImage {
    let cam_inv = camera.inverse();
    // Each body's pose in the camera frame, in parry's convention.
    let poses: Vec<Pose> = bodies
        .iter()
        .map(|(b, pose)| {
            let t = cam_inv * pose * b.fix;
            let q = t.rotation;
            Pose::from_parts(
                Vector::new(
                    t.translation.x as f32,
                    t.translation.y as f32,
                    t.translation.z as f32,
                ),
                parry3d::math::Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
            )
        })
        .collect();
    let (w, h) = (intr.width as usize, intr.height as usize);
    let mut depth = vec![0f32; w * h];
    let mut labels = vec![0u8; w * h];
    depth
        .par_chunks_mut(w)
        .zip(labels.par_chunks_mut(w))
        .enumerate()
        .for_each(|(v, (drow, lrow))| {
            for u in 0..w {
                // Unnormalised direction with unit z: the time of impact is the depth z.
                let dir = Vector::new(
                    ((u as f64 - intr.cx) / intr.fx) as f32,
                    ((v as f64 - intr.cy) / intr.fy) as f32,
                    1.0,
                );
                let ray = Ray::new(Vector::ZERO, dir);
                let mut best = f32::INFINITY;
                for ((b, _), pose) in bodies.iter().zip(&poses) {
                    if let Some(t) = b.shape.cast_ray(pose, &ray, best, true)
                        && t < best
                    {
                        best = t;
                        lrow[u] = b.label;
                    }
                }
                if best.is_finite() {
                    drow[u] = best;
                }
            }
        });
    DepthImage {
        width: intr.width,
        height: intr.height,
        depth,
        labels,
    }
}
