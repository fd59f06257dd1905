//! The depth camera's pinhole intrinsics and image size: what a dataset records, what the renderer
//! images with and what the classifier back-projects with. Here, below both the dataset and the
//! renderer, so that each uses the one definition without depending on the other.

use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels and the image size. Pixel (u, v) has its centre at image
/// coordinates (u, v).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// The Kinect / Asus Xtion depth camera of the paper: 640 x 480, f = 580 px, centred principal
    /// point.
    pub fn xtion() -> Self {
        Self::xtion_scaled(640, 480)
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

    /// The 3D point (camera frame, metres) seen at pixel (x, y) with depth `d_mm` millimetres.
    #[inline]
    pub fn back_project(&self, x: f64, y: f64, d_mm: u16) -> [f32; 3] {
        let z = d_mm as f64 * 1e-3;
        [
            ((x - self.cx) / self.fx * z) as f32,
            ((y - self.cy) / self.fy * z) as f32,
            z as f32,
        ]
    }

    /// The pixel coordinates of a camera-frame point in front of the camera.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        [
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        ]
    }

    /// Whether the point (camera frame, metres) lies in front of the camera and projects inside
    /// the image.
    pub fn in_view(&self, p: [f64; 3]) -> bool {
        if p[2].is_nan() || p[2] <= 0.0 {
            return false;
        }
        let [u, v] = self.project(p);
        (0.0..self.width as f64).contains(&u) && (0.0..self.height as f64).contains(&v)
    }

    /// Pixels per image (`width * height`).
    pub fn pixel_count(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height)
    }

    /// Whether `other` is the same camera: the same image size, and focal lengths and principal
    /// point within [`SAME_CAMERA_PX`] of these.
    pub fn same_camera(&self, other: &Intrinsics) -> bool {
        let near = |a: f64, b: f64| (a - b).abs() <= SAME_CAMERA_PX;
        self.width == other.width
            && self.height == other.height
            && near(self.fx, other.fx)
            && near(self.fy, other.fy)
            && near(self.cx, other.cx)
            && near(self.cy, other.cy)
    }
}

/// How far apart, in pixels, two cameras' focal lengths or principal points may be for
/// [`Intrinsics::same_camera`]: a rounding of the numbers, not a different lens.
pub const SAME_CAMERA_PX: f64 = 0.01;

impl std::fmt::Display for Intrinsics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}x{} px, fx {} fy {} cx {} cy {}",
            self.width, self.height, self.fx, self.fy, self.cx, self.cy
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_back_projected_pixel_projects_back_onto_itself() {
        let c = Intrinsics::xtion();
        let p = c.back_project(100.0, 400.0, 1500);
        let [u, v] = c.project([p[0] as f64, p[1] as f64, p[2] as f64]);
        assert!(
            (u - 100.0).abs() < 1e-3 && (v - 400.0).abs() < 1e-3,
            "{u} {v}"
        );
        assert_eq!(Intrinsics::xtion_scaled(320, 240).fx, 290.0);
        assert_eq!(c.pixel_count(), 640 * 480);
    }

    #[test]
    fn the_same_camera_is_the_same_size_and_lens_to_a_rounding() {
        let c = Intrinsics::xtion();
        let rounded = Intrinsics {
            fx: 580.004,
            cy: 239.996,
            ..c
        };
        assert!(c.same_camera(&rounded));
        assert!(!c.same_camera(&Intrinsics::xtion_scaled(1280, 960)));
        assert!(!c.same_camera(&Intrinsics { fx: 570.3, ..c }));
        assert!(!c.same_camera(&Intrinsics { cx: f64::NAN, ..c }));
        assert_eq!(c.to_string(), "640x480 px, fx 580 fy 580 cx 320 cy 240");
    }

    #[test]
    fn a_camera_reads_and_writes_with_the_field_names_of_dataset_manifests() {
        // The field names and order dataset manifests have always had.
        let json = r#"{"width":640,"height":480,"fx":580.0,"fy":580.0,"cx":320.0,"cy":240.0}"#;
        let c: Intrinsics = serde_json::from_str(json).unwrap();
        assert_eq!(c, Intrinsics::xtion());
        assert_eq!(serde_json::to_string(&c).unwrap(), json);
    }

    #[test]
    fn in_view_is_in_front_and_inside_the_image() {
        let c = Intrinsics::xtion();
        assert!(c.in_view([0.0, 0.0, 1.0]));
        // 0.5 m to the side at 1 m projects to u = 610: inside; 0.6 m to u = 668: outside.
        assert!(c.in_view([0.5, 0.0, 1.0]));
        assert!(!c.in_view([0.6, 0.0, 1.0]));
        assert!(!c.in_view([0.0, -0.5, 1.0]));
        assert!(!c.in_view([0.0, 0.0, -1.0]));
        assert!(!c.in_view([0.0, 0.0, f64::NAN]));
    }
}
