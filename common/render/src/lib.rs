//! Depth and part-label rendering of a robot in a scene, and the structured-light sensor model.
//!
//! The renderer rasterises triangles (meshes as loaded, primitives tessellated finely enough that
//! the chord error stays under 0.1 mm) into a z-buffer, in horizontal bands in parallel. It is
//! exact for planar faces and deterministic whatever the thread count. Projector shadows come from a
//! second pass from the projector's viewpoint (a shadow map), which plays the part of the
//! "second ray from the projector" of the paper's simulator. A per-pixel parry ray caster is kept as
//! the reference that tests check the rasteriser against ([`raycast`]).
//!
//! Conventions: depth is z along the optical axis (not the ray length); the camera frame is x right,
//! y down, z forward; pixel (u, v) has its centre at image coordinates (u, v).

pub mod camera_model;
pub mod noise;
pub mod raster;
pub mod raycast;
pub mod scene;
pub mod sensor;
pub mod tessellate;

/// The camera the renderer images with (defined in the robot crate, shared with the dataset).
pub use armpose_robot::Intrinsics;
pub use camera_model::DepthCamera;
pub use raster::{DepthImage, Rasterizer};
pub use scene::{Body, Owner, RenderScene};
pub use sensor::SensorModel;
