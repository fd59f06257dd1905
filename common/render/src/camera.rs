//! Pinhole camera intrinsics.

use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels. Pixel (u, v) has its centre at image coordinates (u, v).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// The Kinect / Asus Xtion depth camera of the paper: 640 x 480, f = 580 px, centred principal point.
    pub fn xtion() -> Self {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 580.0,
            fy: 580.0,
            cx: 320.0,
            cy: 240.0,
        }
    }

    /// The same camera at another resolution, focal length scaled with the width.
    pub fn xtion_scaled(width: u32, height: u32) -> Self {
        let s = width as f64 / 640.0;
        Intrinsics {
            width,
            height,
            fx: 580.0 * s,
            fy: 580.0 * s,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
        }
    }

    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// The 3D point (camera frame) seen at pixel (u, v) with depth z.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        [(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z]
    }

    /// The pixel coordinates of a camera-frame point in front of the camera.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        [
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        ]
    }
}
