//! A depth camera: the rasteriser for the camera and the projector, followed by the sensor model.

use nalgebra::{Isometry3, Translation3};

use crate::raster::{DepthImage, Rasterizer};
use crate::scene::RenderScene;
use crate::sensor::SensorModel;
use armpose_robot::Intrinsics;

/// Renders what a structured-light camera would return.
#[derive(Debug, Clone)]
pub struct DepthCamera {
    pub intrinsics: Intrinsics,
    pub sensor: SensorModel,
    camera: Rasterizer,
    projector: Option<(Rasterizer, Intrinsics)>,
}

impl DepthCamera {
    /// A camera with these intrinsics and sensor model.
    pub fn new(intrinsics: Intrinsics, sensor: SensorModel) -> Self {
        let projector = sensor.shadows.then(|| {
            let near = sensor.range_m.map(|r| r.0).unwrap_or(0.3).max(0.1);
            let p = sensor
                .projector_intrinsics(&intrinsics, sensor.projector_margin(&intrinsics, near));
            (Rasterizer::new(p), p)
        });
        DepthCamera {
            intrinsics,
            sensor,
            camera: Rasterizer::new(intrinsics),
            projector,
        }
    }

    /// One frame: `poses` are the scene's body poses in the root frame, `camera` the optical frame's pose.
    pub fn capture(
        &self,
        scene: &RenderScene,
        poses: &[Isometry3<f64>],
        camera: &Isometry3<f64>,
        seed: u64,
        frame: u64,
    ) -> DepthImage {
        let mut img = self.camera.render(scene, poses, camera);
        let proj = self.projector.as_ref().map(|(r, pintr)| {
            let pose = camera * Translation3::new(self.sensor.baseline_m, 0.0, 0.0);
            (r.render(scene, poses, &pose).depth, *pintr)
        });
        self.sensor.apply(
            &mut img,
            proj.as_ref().map(|(d, i)| (d.as_slice(), i)),
            &self.intrinsics,
            seed,
            frame,
        );
        img
    }
}
